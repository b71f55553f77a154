"""Trackers, chosen by ``slam.tracking.frontend`` from :data:`FRONTENDS`:

* ``dense``: coarse-to-fine RGB-D alignment to the reference keyframe from a
  constant-velocity guess (:mod:`nidtools.slam.tracking.frontends.dense`);
* ``hybrid``: ORB features matched to the keyframe and solved by RANSAC PnP, whose
  pose starts and whose inliers anchor the dense alignment
  (:mod:`nidtools.slam.tracking.frontends.hybrid`).

Each is a :class:`~nidtools.slam.tracking.frontends.base.Frontend`; :func:`build_frontend` makes
the configured one. :data:`FRONTENDS` is :data:`nidtools.registry.FRONTENDS`: a plug-in
package adds one through the ``nidtools.frontends`` entry point group.
"""

from __future__ import annotations

from nidtools.camera import PinholeCamera
from nidtools.config import TrackingConfig
from nidtools.registry import FRONTENDS
from nidtools.slam.graph.posegraph import EdgeMeasurement
from nidtools.slam.tracking.frontends.base import (
    FrameView,
    Frontend,
    Overlap,
    TrackResult,
)

__all__ = [
    "FRONTENDS",
    "EdgeMeasurement",
    "FrameView",
    "Frontend",
    "Overlap",
    "TrackResult",
    "build_frontend",
]


def build_frontend(camera: PinholeCamera, cfg: TrackingConfig) -> Frontend:
    """The front-end ``cfg.frontend`` names."""
    return FRONTENDS.load(cfg.frontend)(camera, cfg)
