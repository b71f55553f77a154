"""What every segmenter backend returns and is: the protocol, without any backend.

Backends (:mod:`nidtools.preprocess.segmenter` for ``none`` and ``masks``,
:mod:`nidtools.preprocess.yolo`) import this module, never each other; they are chosen by
name from :data:`nidtools.preprocess.segmenter.BACKENDS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from nidtools.camera import Undistorter
from nidtools.config import PreprocessConfig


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
    """``segmenter(color_rgb, name) -> Segmentation``, plus what frames.h5 records of it."""

    name: str
    class_names: list[str] | tuple[str, ...]
    model_path: str
    model_sha256: str
    masked_classes: tuple[str, ...]
    """The class names whose pixels it marks dynamic (empty: it has no classes)."""

    def __call__(self, color_rgb: np.ndarray, name: str) -> Segmentation: ...


class SegmenterFactory(Protocol):
    """A backend's entry point: the segmenter its settings ask for, loaded and checked.

    Args:
        settings: the backend's section (``preprocess.<name>``) as its config class.
        cfg: the ``preprocess`` section.
        dataset_root: the dataset folder (relative paths in ``settings`` are resolved there).
        undistorter: the dataset's undistortion, when its frames are undistorted.
        threads: the stage's thread budget.
    """

    def __call__(
        self,
        settings: Any,
        cfg: PreprocessConfig,
        dataset_root: Path,
        undistorter: Undistorter | None,
        threads: int,
    ) -> Segmenter: ...


@dataclass(frozen=True)
class SegmenterBackend:
    """A backend as :data:`nidtools.preprocess.segmenter.BACKENDS` names it (each
    backend module's ``BACKEND``)."""

    config_class: type
    """A dataclass of its settings, the section ``preprocess.<name>`` (beside the backend,
    checked like every config section)."""
    build: Callable[..., Any]
    """Its :class:`SegmenterFactory`, called with its settings as its config class."""
    takes_model: bool = False
    """Whether its settings have a ``model`` file, which ``--model`` sets."""
