"""The slam stage: tracking and mapping on a neural implicit map (``nid slam``).

Its rooms, each importing only those above it in this list:

* :mod:`~nidtools.slam.alignment`: image pyramids, dense odometry, ORB features, PnP;
* :mod:`~nidtools.slam.graph`: keyframes, the tracking graph, the pose graph, the
  bundle adjustment;
* :mod:`~nidtools.slam.mapping`: the map's kinds, rendering, the mapper and the process
  it runs in, inpainting;
* :mod:`~nidtools.slam.tracking`: the tracker, its front-ends, motion model and masks;
* :mod:`~nidtools.slam.system`: the per-frame loop that ties them;
* :mod:`~nidtools.slam.run`: a ``nid slam`` call's files in and out, ``ckpt.pt``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nidtools.slam.run.pipeline import SlamSummary, run_slam

__all__ = ["SlamSummary", "run_slam"]


def __getattr__(name: str) -> Any:
    # Lazy, so that the mapping process (it imports map_server) does not import the
    # pipeline: its start, measured on fr1/rpy from 600, shrank from 4.3-4.8 to 2.8-3.0 s.
    if name in __all__:
        from nidtools.slam.run import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'nidtools.slam' has no attribute {name!r}")
