# A Make pipeline over several sequences; each stage reruns only when its inputs change.
#   make -f examples/Makefile DATA=../shared/data/tum MODEL=yolov8n-seg.onnx
# Files are the interface between stages, so any one can be rerun on its own.

DATA   ?= data/tum
MODEL  ?= yolov8n-seg.onnx
RUN    ?= run
SEQS   ?= $(notdir $(wildcard $(DATA)/rgbd_dataset_*))

all: $(foreach s,$(SEQS),$(RUN)/$(s)/frames.h5)

$(RUN)/%/frames.h5: $(DATA)/%/rgb.txt $(MODEL)
	nid preprocess $(DATA)/$* -o $(RUN)/$* --model $(MODEL) --quiet

.PHONY: all
