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
    # alignment: over six start frames of the shared crowd part, dense alone 3.85 cm ATE
    # (2.17-6.82) against 2.12 (2.01-2.21) with the bundle adjustment below
    # (docs/decisions/2026-12-25-real-sensor.md).
    frontend: hybrid
    # This sensor's background lies at 3-4 m, where its depth is 5-10x noisier than at
    # 1 m: each point-to-plane residual is weighted by both depths' axial noise, so that
    # depth no longer outvotes the colour (pairs 10 frames apart: 0.66 -> 0.42 deg of
    # rotation error). Not the default: with movers no segmenter masked (a synthetic
    # room with people at 160x120), the weaker geometry let them pull the first
    # alignment (3.1 -> 16.9 cm ATE).
    depth_noise: 2.0
    # Auto-exposure moves this recording's static background 114-163 of 255 as people
    # pass: the exposure ratio of each pair is fitted, so it is not taken for a turn
    # (pairs from the ground truth: 1.50x over-rotated photometrically, 1.02x fitted).
    photo_gain: true
  bundle:
    # After the last frame, every keyframe's pose is adjusted on ORB landmarks together
    # with the dense edges (GTSAM): the features do not share this sensor's depth and
    # exposure errors. Shared crowd part, six start frames: 3.38 -> 2.12 cm. Not on TUM
    # fr1, whose fast turns blur the features and offset colour from depth (fr1/rpy 1.75
    # -> 1.88-2.14 cm with it).
    at: end
  motion:
    # A pose 1-2 deg off tilts this sensor's far wall (3.5 m) by several centimetres,
    # more than the noise model allows: a frame is in front of a keyframe's prediction
    # only by 3% of its depth or more. Motion-only share of a frame on the shared part
    # 3.61 -> 2.4%.
    margin_ratio: 0.03
