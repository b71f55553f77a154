# Bonn RGB-D Dynamic (https://www.ipb.uni-bonn.de/data/rgbd-dynamic-dataset/), TUM layout.
# Depth is registered to colour at 5000 units per metre; the dataset's own
# calibration, whose small distortion the images still carry.
dataset:
  layout: tum
  camera: bonn
  depth_scale: 5000.0
  association_tolerance_s: 0.02
  undistort: true
preprocess:
  depth_revision:
    tau1_m: 0.1
    min_depth_m: 0.1
    max_depth_m: 6.0
slam:
  tracking:
    # ORB features matched to the keyframe (RANSAC PnP) start and anchor the dense
    # alignment, and win where many of them agree on a pose the dense solution stays far
    # from: on this recording an ORB + PnP probe held (2.8-3.3 cm ATE) where dense
    # alignment drifted (15.5 cm on a part without people). Not measured here on Bonn
    # frames (none were at hand); on TUM fr1/rpy and the pasted crowds it matches the
    # dense front-end (nidtools/config.py, TrackingConfig.frontend).
    frontend: hybrid
