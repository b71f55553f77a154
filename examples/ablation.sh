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
# One variant: track and map, mesh, evaluate (its own folder; run beside others with JOBS).
variant() {
    local name=$1 frames=$2 overrides=$3
    local sets=("${common[@]}") run="$out/$name" mesh=()
    for o in $overrides; do sets+=(--set "$o"); done
    nid slam "$out/$frames/frames.h5" -o "$run" --overwrite -q "${sets[@]}"
    nid extract-mesh "$run/ckpt.pt" -o "$run/mesh.ply" -q "${common[@]}"
    if [ -f "$data/mesh_seen.ply" ]; then mesh=(--mesh "$run/mesh.ply" --gt-mesh "$data/mesh_seen.ply"); fi
    nid evaluate "$run/traj.txt" --gt "$gt" "${mesh[@]}" -o "$run/metrics.json" -q "${common[@]}"
}

# JOBS=N runs N variants at once (give each `--set slam.threads=...` through SET so that
# jobs x threads fits the cores); the default runs them one after another.
jobs=${JOBS:-1}
runs=()
pids=()
for line in "${variants[@]}"; do
    read -r name frames overrides <<<"$line"
    runs+=("$out/$name")
    rm -f "$out/$name/metrics.json"  # an earlier run's must not stand for a failed one
    if [ "$jobs" -le 1 ]; then
        variant "$name" "$frames" "$overrides"
        continue
    fi
    while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || true; done
    variant "$name" "$frames" "$overrides" &
    pids+=($!)
done
failed=0
for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
for run in "${runs[@]}"; do
    [ -f "$run/metrics.json" ] || { echo "error: variant $(basename "$run") failed" >&2; failed=1; }
done
[ "$failed" -eq 0 ] || exit 1
nid summarize "${runs[@]}" --csv "$out/ablation.csv" --md "$out/ablation.md"
