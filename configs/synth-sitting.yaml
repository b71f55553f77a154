# A mildly dynamic synthetic sequence (the TUM "sitting" regime): two people moving slowly.
synth:
  actors: 2
  actor_speed_mps: 0.1
  actor_distance_m: [1.6, 2.2]
