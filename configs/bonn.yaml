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
