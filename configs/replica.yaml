# Replica in the NICE-SLAM layout (results/frame*.jpg, depth*.png, traj.txt).
# Rendered, noise-free depth at 6553.5 units per metre (or as cam_params.json says);
# no moving objects, so no segmentation by default.
dataset:
  layout: replica
  camera: replica
preprocess:
  segmenter: none
  depth_revision:
    tau1_m: 0.1
    min_depth_m: 0.05
    max_depth_m: 10.0
