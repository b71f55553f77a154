"""Trackers, chosen by ``slam.tracking.frontend`` from :data:`FRONTENDS`:

* ``dense``: coarse-to-fine RGB-D alignment to the reference keyframe from a
  constant-velocity guess (:mod:`nidtools.slam.frontends.dense`);
* ``hybrid``: ORB features matched to the keyframe and solved by RANSAC PnP, whose
  pose starts and whose inliers anchor the dense alignment
  (:mod:`nidtools.slam.frontends.hybrid`).

Each is a :class:`~nidtools.slam.frontends.base.Frontend`; :func:`build_frontend` makes
the configured one.
"""

from __future__ import annotations

import importlib

from nidtools.camera import PinholeCamera
from nidtools.config import TrackingConfig
from nidtools.slam.frontends.base import (
    EdgeMeasurement,
    FrameView,
    Frontend,
    MotionModel,
    Overlap,
    TrackResult,
)

__all__ = [
    "FRONTENDS",
    "EdgeMeasurement",
    "FrameView",
    "Frontend",
    "MotionModel",
    "Overlap",
    "TrackResult",
    "build_frontend",
]

FRONTENDS: dict[str, str] = {
    "dense": "nidtools.slam.frontends.dense:DenseFrontend",
    "hybrid": "nidtools.slam.frontends.hybrid:HybridFrontend",
}
"""``slam.tracking.frontend`` -> ``module:class``, imported only when chosen."""


def build_frontend(camera: PinholeCamera, cfg: TrackingConfig) -> Frontend:
    """The front-end ``cfg.frontend`` names."""
    if cfg.frontend not in FRONTENDS:  # the config's Literal refuses this first
        raise ValueError(f"unknown front-end {cfg.frontend!r}; known: {', '.join(FRONTENDS)}")
    module, name = FRONTENDS[cfg.frontend].split(":")
    return getattr(importlib.import_module(module), name)(camera, cfg)
