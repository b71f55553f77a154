# The static synthetic room seen by a camera turning fast in place (like TUM fr1/rpy).
synth:
  actors: 0
  camera_motion: rotation
  frames: 200
