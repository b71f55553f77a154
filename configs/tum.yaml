# TUM RGB-D (https://cvg.cit.tum.de/data/datasets/rgbd-dataset).
# Kinect v1: depth PNGs at 5000 units per metre, unreliable past about 4-5 m.
# Intrinsics come from freiburg1/2/3 in the folder name; fr1 and fr2 are undistorted.
dataset:
  layout: tum
  camera: auto
  depth_scale: 5000.0
  association_tolerance_s: 0.02
  undistort: true
preprocess:
  depth_revision:
    tau1_m: 0.1
    min_depth_m: 0.1
    max_depth_m: 6.0
