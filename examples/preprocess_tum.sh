#!/usr/bin/env bash
# Preprocess a TUM RGB-D / Bonn sequence with your own YOLO-seg export.
#   examples/preprocess_tum.sh DATASET_DIR MODEL.onnx [OUT_DIR]
# Export a model once with Ultralytics: `yolo export model=yolov8n-seg.pt format=onnx`.
set -euo pipefail
dataset=${1:?usage: $0 DATASET_DIR MODEL.onnx [OUT_DIR]}
model=${2:?usage: $0 DATASET_DIR MODEL.onnx [OUT_DIR]}
out=${3:-run/$(basename "$dataset")}

nid preprocess "$dataset" -o "$out" --model "$model"
nid info "$out/frames.h5"
