"""The preprocess stage: depth revision, segmentation of movable objects, mask refinement."""

from nidtools.preprocess.depth_revision import revise_depth
from nidtools.preprocess.pipeline import PreprocessSummary, default_out_dir, run_preprocess
from nidtools.preprocess.refine import refine_mask

__all__ = ["PreprocessSummary", "default_out_dir", "refine_mask", "revise_depth", "run_preprocess"]
