"""Segmenters: what marks a frame's dynamic objects.

Three kinds, chosen by ``preprocess.segmenter``:

* ``yolo``: a YOLO instance-segmentation network (:mod:`nidtools.preprocess.yolo`);
* ``masks``: per-frame mask PNGs that another tool wrote, named like the colour
  frames;
* ``none``: nothing is dynamic (static scenes).

Each is a callable ``segmenter(color_rgb, name) -> Segmentation``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from nidtools.artifacts.frames import DETECTION_DTYPE
from nidtools.camera import Undistorter
from nidtools.config import MaskFilesConfig, PreprocessConfig
from nidtools.errors import ConfigError, DatasetError
from nidtools.imageio import read_mask


@dataclass
class Segmentation:
    """A segmenter's answer for one frame.

    Attributes:
        mask: (H, W) bool, True where a dynamic object is.
        detections: (K,) rows of :data:`~nidtools.artifacts.frames.DETECTION_DTYPE`
            (empty for segmenters that do not detect).
    """

    mask: np.ndarray
    detections: np.ndarray


class Segmenter(Protocol):
    name: str
    class_names: list[str] | tuple[str, ...]
    model_path: str
    model_sha256: str

    def __call__(self, color_rgb: np.ndarray, name: str) -> Segmentation: ...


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


def build_segmenter(
    cfg: PreprocessConfig,
    dataset_root: Path,
    undistorter: Undistorter | None = None,
    threads: int = 1,
) -> Segmenter:
    """The segmenter ``cfg`` asks for, loaded and checked before any frame is processed.

    ``threads``: the stage's thread budget, what the network uses unless
    ``preprocess.yolo.threads`` says otherwise.
    """
    if cfg.segmenter == "none":
        return NoSegmenter()
    if cfg.segmenter == "masks":
        if not cfg.masks.dir:
            raise ConfigError(
                "segmenter 'masks' needs preprocess.masks.dir, the folder of per-frame mask PNGs"
            )
        mask_dir = Path(cfg.masks.dir)
        if not mask_dir.is_absolute() and not mask_dir.exists():
            mask_dir = Path(dataset_root) / mask_dir
        return MaskFileSegmenter(mask_dir, cfg.masks, undistorter)
    from nidtools.preprocess.yolo import YoloSegmenter

    if not cfg.yolo.model:
        raise ConfigError(
            "segmenter 'yolo' needs a model: pass --model FILE (an Ultralytics YOLO-seg ONNX "
            "export) or choose --segmenter masks or none"
        )
    yolo_cfg = replace(cfg.yolo, threads=cfg.yolo.threads or threads)
    return YoloSegmenter(Path(cfg.yolo.model), yolo_cfg)
