# A highly dynamic synthetic sequence (the TUM "walking" regime): two people walking
# close to the camera, covering 20-40% of many frames.
synth:
  actors: 2
  actor_speed_mps: 1.0
  actor_distance_m: [1.0, 1.4]
