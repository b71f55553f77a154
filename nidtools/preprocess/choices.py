"""What ``nid preprocess`` chose, and why, as the short block it prints before the first
frame: layout, camera and its source, undistortion, config, segmenter, model and the
classes it masks, and the output file. A user's own recording is read right only when
these are right, and before this block a wrong camera (fr1 frames read with fr3
intrinsics) showed only as a worse ATE.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from nidtools.datasets.base import RGBDSequence
from nidtools.preprocess.segmentation import Segmenter

#: Masked class names listed in full up to this many; more are counted.
_LISTED = 6


@dataclass(frozen=True)
class Sources:
    """Why the CLI settled what it did before the library ran: ``config`` (the
    ``--config`` files, or the preset picked for the layout) and ``model`` (the flag,
    environment variable, config key or folder the model came from; empty if none)."""

    config: str = ""
    model: str = ""


def choices_block(
    seq: RGBDSequence,
    segmenter: Segmenter,
    out_path: Path,
    undistort_asked: bool,
    sources: Sources,
) -> list[str]:
    """The lines of the block (no trailing newline), each ``name  what (why)``."""
    cam = seq.raw_camera
    frames = f"{len(seq)} frames"
    if seq.skipped_no_depth:
        n = seq.skipped_no_depth
        frames += f", {n} colour frame{'s' if n > 1 else ''} without depth skipped"
    lines = [
        f"dataset    {seq.root} ({seq.layout} layout; {frames})",
        f"camera     {cam.width}x{cam.height}, fx {cam.fx:g} fy {cam.fy:g} cx {cam.cx:g} "
        f"cy {cam.cy:g} ({seq.camera_source or 'given'})",
    ]
    if seq.undistorter is not None:
        k = " ".join(f"{d:g}" for d in cam.distortion)
        lines.append(f"undistort  yes, distortion {k} removed (dataset.undistort)")
    elif cam.is_distorted and not undistort_asked:
        lines.append("undistort  no: dataset.undistort is off, the distortion is kept")
    else:
        lines.append("undistort  no: the camera has no distortion")
    if sources.config:
        lines.append(f"config     {sources.config}")
    lines.append(f"segmenter  {_segmenter_line(segmenter, sources.model)}")
    lines.append(f"output     {out_path}")
    return lines


def _segmenter_line(segmenter: Segmenter, model_source: str) -> str:
    name = segmenter.name
    if name == "none":
        return "none: no pixel marked dynamic; slam's motion masks alone find the movers"
    what = name
    if segmenter.model_path:
        what += f", model {segmenter.model_path}"
        if model_source:
            what += f" (from {model_source})"
    masked = tuple(getattr(segmenter, "masked_classes", ()))
    if masked:
        shown = ", ".join(masked[:_LISTED])
        more = f" and {len(masked) - _LISTED} more" if len(masked) > _LISTED else ""
        total = len(segmenter.class_names)
        what += f"; masks {shown}{more} ({len(masked)} of {total} classes; "
        what += f"preprocess.{name}.dynamic_classes)"
    mask_dir = getattr(segmenter, "mask_dir", None)
    if mask_dir is not None:
        what += f": mask files in {mask_dir}"
    return what
