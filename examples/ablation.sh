#!/usr/bin/env bash
# The paper's ablation (Table 4) on any sequence: each design choice switched off in turn,
# plus the paper's own tracking, then one table (`nid summarize`) with a row per variant:
# ATE and RPE, the mesh metrics when the sequence has a ground-truth mesh, and s/frame.
#   examples/ablation.sh DATASET_DIR OUT_DIR [preprocess options, e.g. --model yolo.onnx]
# For a synthetic sequence (its mesh_seen.ply is the ground-truth mesh):
#   nid synth seq --config synth-walking --frames 100 --width 320 --height 240
#   examples/ablation.sh seq ablation --masks-dir masks
# SET="KEY=VALUE ..." adds `--set KEY=VALUE` to every stage, as in examples/Makefile,
# e.g. SET="mesh.voxel_m=0.05" for a quick coarse mesh.
#
# What each switch moves: depth revision, keyframe strategy, masking and the tracking row
# change the poses (and so the map); the rendering switch (stratified sampling) changes
# only the map here, because tracking aligns depth and colour, not renderings, so its
# effect shows in the mesh columns; it reaches the poses only with neural tracking.
set -euo pipefail
data=${1:?usage: $0 DATASET_DIR OUT_DIR [preprocess options]}
out=${2:?usage: $0 DATASET_DIR OUT_DIR [preprocess options]}
shift 2
common=()
for o in ${SET:-}; do common+=(--set "$o"); done
gt="$data/groundtruth.txt"
[ -f "$gt" ] || { echo "error: $gt does not exist: the ablation needs ground truth" >&2; exit 1; }

nid preprocess "$data" -o "$out/pre" -q "${common[@]}" "$@"
nid preprocess "$data" -o "$out/pre_norev" -q --set preprocess.depth_revision.enabled=false \
    "${common[@]}" "$@"

# variant  frames  slam overrides
variants=(
    "full                  pre"
    "no_depth_revision     pre_norev"
    "equidistant_keyframes pre slam.keyframes.strategy=every"
    "stratified_sampling   pre slam.render.n_surf=0 slam.render.drop_outside=false"
    "no_masking            pre slam.use_masks=false"
    "neural_tracking       pre slam.tracking.prealign=false slam.tracking.neural_iters=30"
)
runs=()
for line in "${variants[@]}"; do
    read -r name frames overrides <<<"$line"
    sets=("${common[@]}")
    for o in $overrides; do sets+=(--set "$o"); done
    run="$out/$name"
    nid slam "$out/$frames/frames.h5" -o "$run" --overwrite -q "${sets[@]}"
    nid extract-mesh "$run/ckpt.pt" -o "$run/mesh.ply" -q "${common[@]}"
    mesh=()
    if [ -f "$data/mesh_seen.ply" ]; then mesh=(--mesh "$run/mesh.ply" --gt-mesh "$data/mesh_seen.ply"); fi
    nid evaluate "$run/traj.txt" --gt "$gt" "${mesh[@]}" -o "$run/metrics.json" -q "${common[@]}"
    runs+=("$run")
done
nid summarize "${runs[@]}" --csv "$out/ablation.csv" --md "$out/ablation.md"
