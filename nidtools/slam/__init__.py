"""The slam stage: tracking and mapping on a neural implicit map (``nid slam``).

* :mod:`~nidtools.slam.maps`: the scene representation (one interface, ``slam.map.kind``);
* :mod:`~nidtools.slam.render`, :mod:`~nidtools.slam.rays`: volume rendering;
* :mod:`~nidtools.slam.frontends` (the trackers), :mod:`~nidtools.slam.odometry`,
  :mod:`~nidtools.slam.features`, :mod:`~nidtools.slam.lost`: tracking;
* :mod:`~nidtools.slam.mapper`, :mod:`~nidtools.slam.keyframes`: mapping;
* :mod:`~nidtools.slam.system`: the per-frame loop; :mod:`~nidtools.slam.pipeline`:
  files in and out; :mod:`~nidtools.slam.checkpoint`: ``ckpt.pt``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nidtools.slam.pipeline import SlamSummary, run_slam

__all__ = ["SlamSummary", "run_slam"]


def __getattr__(name: str) -> Any:
    # Lazy, so that the mapping process (it imports map_server) does not import the
    # pipeline: its start, measured on fr1/rpy from 600, shrank from 4.3-4.8 to 2.8-3.0 s.
    if name in __all__:
        from nidtools.slam import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'nidtools.slam' has no attribute {name!r}")
