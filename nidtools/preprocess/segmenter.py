"""Segmenters: what marks a frame's dynamic objects, chosen by ``preprocess.segmenter``
from :data:`BACKENDS`:

* ``yolo``: a YOLO instance-segmentation network (:mod:`nidtools.preprocess.yolo`);
* ``masks``: per-frame mask PNGs that another tool wrote, named like the colour
  frames;
* ``none``: nothing is dynamic (static scenes).

Each is a callable ``segmenter(color_rgb, name) -> Segmentation``
(:mod:`nidtools.preprocess.segmentation`). A new backend is one module with a
:class:`~nidtools.preprocess.segmentation.SegmenterFactory` plus one entry in
:data:`BACKENDS` (and its name in ``PreprocessConfig.segmenter``'s choices).
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np

from nidtools.artifacts.frames import DETECTION_DTYPE
from nidtools.camera import Undistorter
from nidtools.config import MaskFilesConfig, PreprocessConfig
from nidtools.errors import ConfigError, DatasetError
from nidtools.imageio import read_mask
from nidtools.preprocess.segmentation import Segmentation, Segmenter, SegmenterFactory

__all__ = ["BACKENDS", "MaskFileSegmenter", "NoSegmenter", "Segmentation", "build_segmenter"]

BACKENDS: dict[str, str] = {
    "none": "nidtools.preprocess.segmenter:no_segmenter",
    "masks": "nidtools.preprocess.segmenter:mask_files",
    "yolo": "nidtools.preprocess.yolo:from_config",
}
"""Backend name -> ``module:factory``, imported only when chosen (onnxruntime loads only
for ``yolo``)."""


class NoSegmenter:
    """Static scenes: no pixel is dynamic."""

    name = "none"
    class_names: tuple[str, ...] = ()
    model_path = ""
    model_sha256 = ""

    def __call__(self, color_rgb: np.ndarray, name: str = "") -> Segmentation:
        return Segmentation(np.zeros(color_rgb.shape[:2], dtype=bool), np.zeros(0, DETECTION_DTYPE))


class MaskFileSegmenter:
    """Reads ``<dir>/<colour file stem>.png`` for each frame.

    ``dynamic: nonzero`` marks pixels with any non-zero value, ``dynamic: zero``
    those equal to 0. When the dataset's frames are undistorted, the masks (drawn
    on the raw images) are undistorted the same way.
    """

    name = "masks"
    class_names: tuple[str, ...] = ()
    model_path = ""
    model_sha256 = ""

    def __init__(
        self, mask_dir: Path, cfg: MaskFilesConfig, undistorter: Undistorter | None = None
    ):
        self.mask_dir = Path(mask_dir)
        if not self.mask_dir.is_dir():
            raise DatasetError(f"mask folder {self.mask_dir} does not exist")
        self.cfg = cfg
        self._undistorter = undistorter

    def __call__(self, color_rgb: np.ndarray, name: str) -> Segmentation:
        path = self.mask_dir / f"{name}.png"
        if not path.is_file():
            raise DatasetError(f"no mask {path.name} in {self.mask_dir} for colour frame {name}")
        raw = read_mask(path)
        if raw.shape != color_rgb.shape[:2]:
            raise DatasetError(
                f"mask {path} is {raw.shape[1]}x{raw.shape[0]}, the frame "
                f"{color_rgb.shape[1]}x{color_rgb.shape[0]}"
            )
        mask = (raw != 0) if self.cfg.dynamic == "nonzero" else (raw == 0)
        if self._undistorter is not None:
            mask = self._undistorter.depth(mask.astype(np.float32)) > 0.5
        return Segmentation(mask, np.zeros(0, DETECTION_DTYPE))


def no_segmenter(cfg: PreprocessConfig, dataset_root, undistorter, threads) -> NoSegmenter:
    """The ``none`` backend."""
    return NoSegmenter()


def mask_files(
    cfg: PreprocessConfig, dataset_root: Path, undistorter: Undistorter | None, threads: int
) -> MaskFileSegmenter:
    """The ``masks`` backend: ``preprocess.masks.dir``, relative to the dataset if need be."""
    if not cfg.masks.dir:
        raise ConfigError(
            "segmenter 'masks' needs preprocess.masks.dir, the folder of per-frame mask PNGs"
        )
    mask_dir = Path(cfg.masks.dir)
    if not mask_dir.is_absolute() and not mask_dir.exists():
        mask_dir = Path(dataset_root) / mask_dir
    return MaskFileSegmenter(mask_dir, cfg.masks, undistorter)


def build_segmenter(
    cfg: PreprocessConfig,
    dataset_root: Path,
    undistorter: Undistorter | None = None,
    threads: int = 1,
) -> Segmenter:
    """The segmenter ``cfg`` asks for, loaded and checked before any frame is processed.

    ``threads``: the stage's thread budget, what a network uses unless its own config
    says otherwise.
    """
    entry = BACKENDS.get(cfg.segmenter)
    if entry is None:
        raise ConfigError(
            f"unknown segmenter {cfg.segmenter!r} (known: {', '.join(sorted(BACKENDS))})"
        )
    module, name = entry.split(":")
    factory: SegmenterFactory = getattr(importlib.import_module(module), name)
    return factory(cfg, Path(dataset_root), undistorter, threads)
