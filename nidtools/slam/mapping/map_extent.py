"""The world box the map covers, how it grows, and the memory budget that stops it.

Tracking decides the box (the map may run in another process): the first frame's
points (or ``slam.map.bounds``) make it; every new keyframe's points grow it, and the
growth is sent with the next mapping round. Growth that would take the map past its
budget (``slam.map.max_memory_mb``) is refused with one warning and counted, and a view
that would need it is not trusted by tracking (a runaway track must not grow the map
until the machine runs out of memory).
"""

from __future__ import annotations

import logging

import numpy as np

from nidtools.config import MapConfig
from nidtools.slam.mapping.maps import map_budget_bytes, map_class

log = logging.getLogger(__name__)

Box = tuple[np.ndarray, np.ndarray]
"""(lo, hi): (3,) float64 world corners, metres."""


class MapExtent:
    """The box the map covers (or will, once the pending growth is sent)."""

    def __init__(self, cfg: MapConfig):
        self.cfg = cfg
        self.box: Box | None = None
        self.pending: Box | None = None
        """Growth not yet sent to the map (the next round takes it)."""
        self.budget_bytes = map_budget_bytes(cfg)
        self.growth_refused = 0
        """Keyframes whose view the budget kept the map from growing to."""

    @property
    def fixed(self) -> bool:
        """True with ``slam.map.bounds`` given: the box never grows."""
        return self.cfg.bounds is not None

    def bounds_of(self, pts: np.ndarray) -> Box:
        """The box around world points (N, 3), robust to outliers, plus the margin."""
        lo, hi = np.percentile(pts, 0.5, axis=0), np.percentile(pts, 99.5, axis=0)
        margin = self.cfg.margin_m
        return lo - margin, hi + margin

    def start(self, pts: np.ndarray | None) -> Box:
        """The first box: ``slam.map.bounds``, or the one around world points (N, 3)
        (None only with the bounds given)."""
        if self.cfg.bounds is not None:
            b = np.asarray(self.cfg.bounds, dtype=np.float64)
            self.box = (b[:3], b[3:])
        else:
            assert pts is not None
            self.box = self.bounds_of(pts)
        self.pending = None
        return self.box

    def restore(self, pts: np.ndarray) -> None:
        """After a resume: the box the keyframes' points (N, 3) made the map grow to."""
        self.box = self.bounds_of(pts)

    def grown(self, pts: np.ndarray) -> Box | None:
        """The box grown to cover world points (N, 3) (with the margin), or None if that
        would take the map past its budget."""
        assert self.box is not None
        lo, hi = self.bounds_of(pts)
        lo, hi = np.minimum(lo, self.box[0]), np.maximum(hi, self.box[1])
        if map_class(self.cfg.kind).memory_bytes(self.cfg, lo, hi) > self.budget_bytes:
            return None
        return lo, hi

    @property
    def growing(self) -> bool:
        """True once there is a box, unless ``slam.map.bounds`` fixes it."""
        return self.box is not None and not self.fixed

    def fits(self, pts: np.ndarray) -> bool:
        """Whether a view's world points (N, 3) lie within what the budget allows."""
        return not self.growing or self.grown(pts) is not None

    def cover(self, pts: np.ndarray, frame_index: int) -> None:
        """Grow to a new keyframe's points (N, 3), or refuse (warned once) past the budget."""
        if not self.growing:
            return
        box = self.grown(pts)
        if box is None:
            self.growth_refused += 1
            if self.growth_refused == 1:
                log.warning(
                    "the map would grow past its budget of %.0f MB at frame %d "
                    "(slam.map.max_memory_mb): it keeps its extent, and what lies beyond "
                    "is not mapped",
                    self.budget_bytes / 1e6,
                    frame_index,
                )
        else:
            self.box = self.pending = box

    def take_pending(self) -> Box | None:
        """The growth to send with the next request (then none is pending)."""
        grow, self.pending = self.pending, None
        return grow
