"""Segmenters: what marks a frame's dynamic objects, chosen by ``preprocess.segmenter``
from :data:`BACKENDS`:

* ``yolo``: a YOLO instance-segmentation network (:mod:`nidtools.preprocess.yolo`);
* ``masks``: per-frame mask PNGs that another tool wrote, named like the colour
  frames;
* ``none``: nothing is dynamic (static scenes).

Each is a callable ``segmenter(color_rgb, name) -> Segmentation``
(:mod:`nidtools.preprocess.segmentation`). A new backend is one module with a
:class:`~nidtools.preprocess.segmentation.SegmenterBackend` (its settings' config class,
the section ``preprocess.<name>``, and its factory) plus one entry in
:data:`nidtools.registry.SEGMENTERS` (from outside nidtools: an entry point in the
``nidtools.segmenters`` group); :data:`BACKENDS` is that registry.
The config module knows no backend: :func:`with_segmenter_configs` checks each section
against its backend's class, fills in its defaults and refuses sections no backend owns.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from nidtools.artifacts.frames import DETECTION_DTYPE
from nidtools.camera import Undistorter
from nidtools.config import Config, PreprocessConfig, from_dict, to_dict
from nidtools.errors import ConfigError, DatasetError
from nidtools.imageio import read_mask
from nidtools.preprocess.segmentation import Segmentation, Segmenter, SegmenterBackend
from nidtools.registry import SEGMENTERS

__all__ = [
    "BACKENDS",
    "MaskFileSegmenter",
    "MaskFilesConfig",
    "NoSegmenter",
    "Segmentation",
    "backend",
    "build_segmenter",
    "segmenter_settings",
    "set_backend_key",
    "with_segmenter_configs",
]

BACKENDS = SEGMENTERS
"""Backend name -> ``module:attribute`` of its :class:`SegmenterBackend` (onnxruntime
loads only when ``yolo`` builds its segmenter)."""


@dataclass
class MaskFilesConfig:
    """Per-frame dynamic masks written by another tool, one PNG per colour frame."""

    dir: str | None = None
    """Folder of mask PNGs named like the colour frames (relative to the dataset folder
    unless absolute)."""
    dynamic: Literal["nonzero", "zero"] = "nonzero"
    """Which pixels are dynamic: ``nonzero`` (e.g. 255 = object) or ``zero`` (e.g. the
    Mask R-CNN masks of DynaSLAM, where 0 marks people)."""


@dataclass
class NoSettings:
    """A backend without settings (``none``)."""


def backend(name: str) -> SegmenterBackend:
    """The :class:`SegmenterBackend` of a ``preprocess.segmenter`` name."""
    return BACKENDS.load(name)


def segmenter_settings(cfg: PreprocessConfig, name: str) -> Any:
    """The section ``preprocess.<name>`` as its backend's config class (checked, with
    its defaults filled in)."""
    section = cfg.backend_keys.get(name) or {}
    if not isinstance(section, dict):
        raise ConfigError(f"preprocess.{name}: expected a mapping, got {section!r}")
    return from_dict(backend(name).config_class, section, f"preprocess.{name}")


def set_backend_key(cfg: PreprocessConfig, name: str, key: str, value: Any) -> None:
    """Set one of a backend's settings (``--model``, a demo's mask folder)."""
    cfg.backend_keys.setdefault(name, {})[key] = value


def with_segmenter_configs(config: Config) -> Config:
    """``config`` with every backend's section checked and complete (what a stored
    config holds); a section no backend owns is refused as an unknown key."""
    pcfg = config.preprocess
    backend(pcfg.segmenter)  # a known one
    known = [f.name for f in dataclasses.fields(PreprocessConfig) if not f.metadata.get("open")]
    for key in pcfg.backend_keys:
        if key not in BACKENDS:
            close = difflib.get_close_matches(str(key), [*known, *BACKENDS], n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(
                f"unknown config key 'preprocess.{key}'{hint}; known here: "
                f"{', '.join(sorted([*known, *BACKENDS]))}"
            )
    sections = {name: to_dict(segmenter_settings(pcfg, name)) for name in BACKENDS}
    return dataclasses.replace(config, preprocess=dataclasses.replace(pcfg, backend_keys=sections))


class NoSegmenter:
    """Static scenes: no pixel is dynamic."""

    name = "none"
    class_names: tuple[str, ...] = ()
    model_path = ""
    model_sha256 = ""
    masked_classes: tuple[str, ...] = ()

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
    masked_classes: tuple[str, ...] = ()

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


def no_segmenter(settings, cfg: PreprocessConfig, dataset_root, undistorter, threads):
    """The ``none`` backend."""
    return NoSegmenter()


def mask_files(
    settings: MaskFilesConfig,
    cfg: PreprocessConfig,
    dataset_root: Path,
    undistorter: Undistorter | None,
    threads: int,
) -> MaskFileSegmenter:
    """The ``masks`` backend: ``preprocess.masks.dir``, relative to the dataset if need be."""
    if not settings.dir:
        raise ConfigError(
            "segmenter 'masks' needs preprocess.masks.dir, the folder of per-frame mask PNGs"
        )
    mask_dir = Path(settings.dir)
    if not mask_dir.is_absolute() and not mask_dir.exists():
        mask_dir = Path(dataset_root) / mask_dir
    return MaskFileSegmenter(mask_dir, settings, undistorter)


NONE = SegmenterBackend(NoSettings, no_segmenter)
MASKS = SegmenterBackend(MaskFilesConfig, mask_files)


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
    chosen = backend(cfg.segmenter)
    settings = segmenter_settings(cfg, cfg.segmenter)
    return chosen.build(settings, cfg, Path(dataset_root), undistorter, threads)
