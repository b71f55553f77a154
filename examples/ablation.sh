#!/usr/bin/env bash
# The paper's ablation (Table 4) on any sequence: each design choice switched off in turn,
# then one table from `nid evaluate` with a row per variant.
#   examples/ablation.sh DATASET_DIR OUT_DIR [preprocess options, e.g. --model yolo.onnx]
# For a synthetic sequence: `nid synth seq --config synth-walking` then
#   examples/ablation.sh seq ablation --masks-dir masks
set -euo pipefail
data=${1:?usage: $0 DATASET_DIR OUT_DIR [preprocess options]}
out=${2:?usage: $0 DATASET_DIR OUT_DIR [preprocess options]}
shift 2

nid preprocess "$data" -o "$out/pre" -q "$@"
nid preprocess "$data" -o "$out/pre_norev" -q --set preprocess.depth_revision.enabled=false "$@"

nid slam "$out/pre/frames.h5"       -o "$out/full" -q
nid slam "$out/pre_norev/frames.h5" -o "$out/no_depth_revision" -q
nid slam "$out/pre/frames.h5"       -o "$out/equidistant_keyframes" -q --set slam.keyframes.strategy=every
nid slam "$out/pre/frames.h5"       -o "$out/stratified_sampling" -q \
    --set slam.render.n_surf=0 --set slam.render.drop_outside=false
nid slam "$out/pre/frames.h5"       -o "$out/no_masking" -q --set slam.use_masks=false

gt="$data/groundtruth.txt"
nid evaluate "$out"/{full,no_depth_revision,equidistant_keyframes,stratified_sampling,no_masking}/traj.txt \
    --gt "$gt" -o "$out/ablation.json"
