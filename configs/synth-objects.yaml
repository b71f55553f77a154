# Movers that are not people: one person walking and one box pushed back and forth across
# the floor in front of the table. masks/ holds both, masks_people/ only the person: what a
# person-only segmenter (YOLO's 'person') could find, so the box is what it misses.
synth:
  actors: 1
  actor_distance_m: [1.3]
  objects: 1
  object_speed_mps: 0.4
  object_distance_m: [1.75]
