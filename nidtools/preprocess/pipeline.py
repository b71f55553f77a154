"""``nid preprocess``: dataset folder -> ``frames.h5``."""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nidtools.artifacts.frames import FramesWriter, PreprocessedFrame
from nidtools.artifacts.lock import output_lock
from nidtools.config import Config, config_to_yaml
from nidtools.datasets import open_sequence
from nidtools.datasets.base import ground_truth_rows
from nidtools.prefetch import prefetch
from nidtools.preprocess.choices import Sources, choices_block
from nidtools.preprocess.depth_revision import revise_depth
from nidtools.preprocess.refine import refine_mask
from nidtools.preprocess.segmenter import build_segmenter, with_segmenter_configs
from nidtools.progress import Progress
from nidtools.threads import helper_threads, limit_threads, resolve_threads
from nidtools.timing import StageTimer

FRAMES_FILENAME = "frames.h5"


def default_out_dir(dataset_dir: Path) -> Path:
    """Where ``nid preprocess DATASET`` writes without ``-o``: ``run/NAME`` in the
    current folder, NAME the dataset folder's own name (``tum/fr1_rpy`` and
    ``tum/fr1_rpy/`` and ``.`` inside it all give ``run/fr1_rpy``), as
    ``examples/Makefile`` lays out its runs."""
    return Path("run") / Path(dataset_dir).absolute().resolve().name


@dataclass
class PreprocessSummary:
    """What a preprocess run did, for the CLI's closing lines and for benchmarks."""

    output: Path
    frames: int
    skipped_no_depth: int
    seconds: float
    segmenter: str
    file_bytes: int
    mean_dynamic_share: float
    """Mean share of each frame's pixels under the refined mask."""
    frames_with_dynamic: int
    depth_removed_share: float
    """Mean share of valid raw depth that depth revision removed."""
    detections: dict[str, int] = field(default_factory=dict)
    """Detections per class name, all classes."""
    masked_classes: tuple[str, ...] = ()
    """The classes whose detections were masked as dynamic."""
    stage_seconds: dict[str, float] = field(default_factory=dict)
    """Wall-clock seconds per stage; ``read`` is the time spent waiting for the
    background reader, so it is near zero when reading keeps up."""

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")

    def lines(self) -> list[str]:
        out = [
            f"wrote {self.output} ({self.file_bytes / 1e6:.1f} MB): {self.frames} frames "
            f"in {self.seconds:.1f} s ({self.fps:.1f} frames/s)",
        ]
        if self.skipped_no_depth:
            out.append(f"skipped {self.skipped_no_depth} colour frames without depth")
        out.append(
            f"depth revision removed {100 * self.depth_removed_share:.1f}% of valid depth; "
            f"segmenter {self.segmenter}: dynamic objects in {self.frames_with_dynamic} frames, "
            f"{100 * self.mean_dynamic_share:.1f}% of pixels on average"
        )
        if self.stage_seconds and self.frames:
            per = ", ".join(
                f"{k} {1000 * v / self.frames:.1f}" for k, v in self.stage_seconds.items()
            )
            out.append(f"ms per frame: {per}")
        if self.detections:
            top = Counter(self.detections).most_common(6)
            masked = ", ".join(f"{n} {c}" for n, c in top if n in self.masked_classes)
            kept = ", ".join(f"{n} {c}" for n, c in top if n not in self.masked_classes)
            parts = [f"{masked} (masked)" if masked else "", f"{kept} (not masked)" if kept else ""]
            out.append(f"detections: {'; '.join(p for p in parts if p)}")
        return out


def run_preprocess(
    dataset_dir: Path,
    out_dir: Path,
    config: Config,
    progress: bool = True,
    announce: Callable[[list[str]], None] | None = None,
    sources: Sources | None = None,
) -> PreprocessSummary:
    """Preprocess a dataset folder into ``out_dir/frames.h5``.

    ``announce``, if given, gets what was chosen (:func:`choices_block`: camera and its
    source, undistortion, segmenter, masked classes, output) once the dataset and the
    segmenter are open, before the first frame; ``sources`` says why the caller chose
    the config and the model.

    Everything that can be checked before the first frame is (layout, camera, depth
    scale, model, mask folder); the artifact is written atomically, so a failure at
    any frame leaves no partial file and keeps an earlier ``frames.h5`` intact.

    Raises:
        NidError subclasses for bad input (see :mod:`nidtools.errors`).
    """
    with output_lock(Path(out_dir), "nid preprocess"):
        return _run_preprocess(
            Path(dataset_dir), Path(out_dir), config, progress, announce, sources or Sources()
        )


def _run_preprocess(
    dataset_dir: Path,
    out_dir: Path,
    config: Config,
    progress: bool,
    announce: Callable[[list[str]], None] | None,
    sources: Sources,
) -> PreprocessSummary:

    t0 = time.perf_counter()
    config = with_segmenter_configs(config)  # every segmenter's section checked, stored whole
    pcfg = config.preprocess
    threads = resolve_threads(pcfg.threads)
    limit_threads(threads)
    seq = open_sequence(Path(dataset_dir), config.dataset)
    seq.check_depth_scale(config.dataset.max_depth_scale_check_m)
    segmenter = build_segmenter(pcfg, seq.root, seq.undistorter, threads)
    rev = pcfg.depth_revision
    out_path = Path(out_dir) / FRAMES_FILENAME
    if announce is not None:
        announce(choices_block(seq, segmenter, out_path, config.dataset.undistort, sources))
    attrs = {
        "config_yaml": config_to_yaml(config),
        "dataset_dir": str(Path(dataset_dir).resolve()),
        "layout": seq.layout,
        "camera_source": seq.camera_source,
        "segmenter": segmenter.name,
        "model_path": segmenter.model_path,
        "model_sha256": segmenter.model_sha256,
        "class_names": json.dumps(segmenter.class_names),
        "undistorted": seq.undistorter is not None,
        "skipped_no_depth": seq.skipped_no_depth,
    }
    if seq.gt_range_s is not None:
        outside, in_gaps = seq.ground_truth_gaps()
        attrs |= {"gt_outside_range": outside, "gt_in_gaps": in_gaps}
        attrs["gt_max_span_s"] = seq.gt_max_span_s
    dyn_share, removed_share = [], []
    det_counts: Counter = Counter()
    # A bar on a terminal, a line every NID_PROGRESS_SECONDS in a log (nidtools/progress.py).
    bar = Progress(len(seq), "preprocess", "frame", enabled=progress)
    timer = StageTimer()
    try:
        with FramesWriter(
            out_path,
            seq.camera,
            attrs,
            pcfg.compression,
            len(seq),
            helper_threads(threads),
            depth_units_per_m=seq.depth_scale,
        ) as writer:
            if seq.gt_path is not None:
                writer.set_ground_truth(ground_truth_rows(seq.gt_path, seq.timestamps_s))
            frames = prefetch(seq.__getitem__, len(seq), 3, helper_threads(threads))
            for frame in timer.timed_iter(frames, "read"):
                raw = frame.depth_m
                with timer("depth revision"):
                    depth = (
                        revise_depth(raw, rev.tau1_m, rev.min_depth_m, rev.max_depth_m)
                        if rev.enabled
                        else raw
                    )
                with timer("segmentation"):
                    seg = segmenter(frame.color_rgb, frame.name)
                with timer("refinement"):
                    mask = (
                        refine_mask(
                            seg.mask, depth, pcfg.refine.radius_px, pcfg.refine.min_valid_share
                        )
                        if pcfg.refine.enabled
                        else seg.mask
                    )
                with timer("write"):
                    writer.append(
                        PreprocessedFrame(
                            index=frame.index,
                            timestamp_s=frame.timestamp_s,
                            name=frame.name,
                            color_rgb=frame.color_rgb,
                            depth_raw_m=raw,
                            depth_m=depth,
                            mask_raw=seg.mask,
                            mask=mask,
                            T_world_cam=frame.T_world_cam,
                            detections=seg.detections,
                        )
                    )
                dyn_share.append(float(mask.mean()))
                n_valid = int(np.count_nonzero(raw))
                removed_share.append(1 - np.count_nonzero(depth) / n_valid if n_valid else 0.0)
                for cid in seg.detections["class_id"]:
                    det_counts[segmenter.class_names[cid]] += 1
                bar.update()
            with timer("write"):
                writer.commit()
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    return PreprocessSummary(
        output=out_path,
        frames=len(dyn_share),
        skipped_no_depth=seq.skipped_no_depth,
        seconds=seconds,
        segmenter=segmenter.name,
        file_bytes=out_path.stat().st_size,
        mean_dynamic_share=float(np.mean(dyn_share)) if dyn_share else 0.0,
        frames_with_dynamic=int(np.count_nonzero(dyn_share)),
        depth_removed_share=float(np.mean(removed_share)) if removed_share else 0.0,
        detections=dict(det_counts),
        masked_classes=tuple(getattr(segmenter, "masked_classes", ())),
        stage_seconds=dict(timer.seconds),
    )
