# The workflow's config (workflow/Snakefile): which sequences, which variants, and what
# each job may use. `snakemake --cores 2` runs this one: two small synthetic sequences
# with different camera motion, each with two variants, end to end with no data and no
# network, in a few minutes. Copy it for your benchmark and pass --configfile.

# Where the artifacts go: RESULTS/SEQUENCE/VARIANT/{traj.txt,ckpt.pt,log.jsonl,mesh.ply,
# metrics.json}, RESULTS/SEQUENCE/frames.h5, RESULTS/summary.{csv,md,png}.
results: results

# The nid command (e.g. /path/to/venv/bin/nid, or "apptainer exec nid.sif nid").
nid: nid

# Sequences: a dataset folder (`path`, any layout `nid preprocess` reads) or a synthetic
# one (`synth`: options of `nid synth`, written to RESULTS/sequences/NAME). Optional:
#   preset:    config preset or YAML (default: what the layout suggests; tum for synth)
#   model:     YOLO-seg ONNX model for preprocess (real data)
#   segmenter: none | masks | yolo
#   gt:        ground-truth trajectory (default: DATASET/groundtruth.txt)
#   gt_mesh:   ground-truth mesh for the reconstruction metrics (synth: mesh_seen.ply)
#   set:       [KEY=VALUE, ...] overrides for every stage of this sequence
sequences:
  - name: synth_handheld
    synth: {frames: 24, width: 160, height: 120, motion: handheld, actors: 1, seed: 0}
  - name: synth_rotation
    synth: {frames: 24, width: 160, height: 120, motion: rotation, actors: 0, seed: 1}
  # A real sequence (TUM RGB-D fr3/walking_xyz, with the YOLO model):
  # - name: fr3_walking_xyz
  #   path: data/tum/rgbd_dataset_freiburg3_walking_xyz
  #   model: models/yolov8n-seg.onnx

# Variants: named lists of --set overrides, each run on every sequence. A variant that
# sets preprocess.* or dataset.* keys gets its own frames.h5; others share one.
variants:
  - name: default
    set: []
  - name: no_pose_graph
    set: [slam.graph.enabled=false]
  # - name: no_masks
  #   set: [slam.use_masks=false]

# Threads per job (passed as `nid --threads`); Snakemake's --cores caps them.
threads: {preprocess: 1, slam: 2, mesh: 1}

# Memory (resources: mem_mb; SLURM's --mem) and time limits (runtime, minutes) per
# rule. slam at 640x480 peaks near 1.3 GB over 1000 frames (bench/bench_baselines.py).
mem_mb: {synth: 1000, preprocess: 2000, slam: 3000, mesh: 2000, evaluate: 2000, summary: 1000}
runtime_min: {synth: 30, preprocess: 60, slam: 240, mesh: 30, evaluate: 30, summary: 10}
