# The static synthetic room along one closed 6.7 m loop (20 s, ~0.33 m/s), ending where it started.
synth:
  actors: 0
  camera_motion: loop
  frames: 600
