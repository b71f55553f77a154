# The whole chain per sequence with Make: preprocess -> slam -> extract-mesh -> evaluate,
# then one summary table over every sequence. Each file is rebuilt only when what it is
# made from changes, so rerunning after an edit redoes only what it reaches.
#
#   make -f examples/Makefile DATA=data/tum MODEL=yolov8n-seg.onnx -j2
#   make -f examples/Makefile DATA=data/tum PATTERN='rgbd_dataset_freiburg3_walking_*'
#   make -f examples/Makefile DATA=data/tum run/rgbd_dataset_freiburg1_xyz/metrics.json
#
# Variables: DATA (a folder of sequence folders, any layout `nid preprocess` reads),
# PATTERN (which of them), MODEL (YOLO-seg ONNX model; without it, `nid preprocess`
# looks for one as it always does: $NID_MODEL, the config, the per-user folder of
# `nid info --models`, else it goes on without segmentation and says so), END (one
# past the last frame of each sequence; default: all), RUN (output folder), THREADS
# (each job's `nid --threads`: with -jN keep N x THREADS <= your cores), NID (the nid
# command), SET (extra `--set KEY=VALUE ...` for every stage). Ground truth: DATASET/groundtruth.txt, and DATASET/mesh_seen.ply for
# the mesh metrics where it exists (`nid synth` sequences).
#
# Outputs: RUN/SEQ/{frames.h5,traj.txt,ckpt.pt,log.jsonl,mesh.ply,metrics.json,evaluated},
# RUN/summary.{csv,md,png}. A failed stage leaves nothing Make would take as built
# (every nid write is atomic, and .DELETE_ON_ERROR removes a target whose recipe failed).

DATA    ?= data/tum
PATTERN ?= *
MODEL   ?=
END     ?=
RUN     ?= run
THREADS ?= 1
NID     ?= nid
SET     ?=

SEQS := $(sort $(notdir $(patsubst %/,%,$(wildcard $(DATA)/$(PATTERN)/))))
ifeq ($(strip $(SEQS)),)
$(error no sequence folder matches $(DATA)/$(PATTERN) (DATA is relative to $(CURDIR)); set DATA=FOLDER, a folder of sequence folders such as ../shared/data/tum, and PATTERN)
endif

ifneq ($(strip $(MODEL)),)
ifeq ($(wildcard $(MODEL)),)
$(error model $(MODEL) not found; set MODEL=FILE (a YOLO-seg ONNX export), or leave MODEL out and nid preprocess looks where `nid info --models` says)
endif
endif

PREPROCESS_ARGS := $(if $(MODEL),--model $(MODEL)) $(if $(END),--end $(END))
SETS := $(foreach s,$(SET),--set $(s))
GT_MESH = $(wildcard $(DATA)/$*/mesh_seen.ply)

.DELETE_ON_ERROR:
.SECONDARY:
.PHONY: all clean

all: $(RUN)/summary.md

# The dataset folder's files, so that a changed or added frame reruns its chain.
$(RUN)/%/frames.h5: $(DATA)/% $(MODEL)
	$(NID) preprocess $(DATA)/$* -o $(RUN)/$* $(PREPROCESS_ARGS) --threads $(THREADS) $(SETS) --quiet

# One recipe makes all three (a pattern rule with several targets runs once for them).
$(RUN)/%/traj.txt $(RUN)/%/ckpt.pt $(RUN)/%/log.jsonl: $(RUN)/%/frames.h5
	$(NID) slam $< -o $(RUN)/$* --overwrite --threads $(THREADS) $(SETS) --quiet

$(RUN)/%/mesh.ply: $(RUN)/%/ckpt.pt
	$(NID) extract-mesh $< -o $@ --threads $(THREADS) $(SETS) --quiet

EVALUATE = $(NID) evaluate $(RUN)/$*/traj.txt --gt $(DATA)/$*/groundtruth.txt \
  $(if $(GT_MESH),--mesh $(RUN)/$*/mesh.ply --gt-mesh $(GT_MESH)) -o $(RUN)/$*/metrics.json \
  $(SETS) --quiet

$(RUN)/%/metrics.json: $(RUN)/%/traj.txt $(RUN)/%/mesh.ply
	$(EVALUATE)

# What `all` evaluates through: a trajectory of fewer than 3 poses cannot be aligned to
# its ground truth, so such a sequence (the 3-frame fr3/walking_xyz sample tracks 2)
# gets a warning and no metrics.json and is left out of the summary, rather than
# stopping every other sequence. The stamp says it was looked at, so a rerun skips it.
$(RUN)/%/evaluated: $(RUN)/%/traj.txt $(RUN)/%/mesh.ply
	@poses=$$(grep -cv '^#' $(RUN)/$*/traj.txt); \
	if [ "$$poses" -lt 3 ]; then \
	  echo "warning: $* has $$poses tracked frame(s), too few to evaluate (3 needed): left out of the summary" >&2; \
	  rm -f $(RUN)/$*/metrics.json; \
	else \
	  echo '$(EVALUATE)' && $(EVALUATE); \
	fi
	@touch $@

# The runs with metrics, once their recipes ran ($(wildcard) in a recipe is expanded
# then, not when the Makefile is read).
$(RUN)/summary.md: $(foreach s,$(SEQS),$(RUN)/$(s)/evaluated $(RUN)/$(s)/log.jsonl)
	$(NID) summarize $(patsubst %/metrics.json,%,$(wildcard $(addsuffix /metrics.json,$(addprefix $(RUN)/,$(SEQS))))) \
	  --csv $(RUN)/summary.csv --md $@ --plot $(RUN)/summary.png

clean:
	rm -rf $(RUN)
