"""What each mapping round is sent (step 6 of :mod:`nidtools.slam.system`'s loop): which
keyframes, at which poses, with the current frame or not, how many steps, and the
growth of the map's box that must come first.

Rounds alternate between keyframes chosen for coverage (those that together see the
most of the scene) and keyframes that overlap the current frame, drawn at random
(paper, Method B; ``slam.mapping.selection``), with tracking's generator, so the
choice does not depend on where the map runs.
"""

from __future__ import annotations

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import MappingConfig
from nidtools.slam.graph.keyframe_graph import KeyframeGraph
from nidtools.slam.graph.keyframes import (
    backproject,
    round_kind,
    select_by_coverage,
    select_by_overlap,
)
from nidtools.slam.mapping.map_extent import MapExtent
from nidtools.slam.mapping.map_server import RoundRequest


class RoundPlanner:
    """Makes the :class:`RoundRequest` s of a run, counting them (the selection
    alternates by round)."""

    def __init__(
        self,
        camera: PinholeCamera,
        cfg: MappingConfig,
        graph: KeyframeGraph,
        extent: MapExtent,
        rng: np.random.Generator,
    ):
        self.camera = camera
        self.cfg = cfg
        self.graph = graph
        self.extent = extent
        self.rng = rng
        self.rounds = 0
        """Rounds planned so far (checkpointed as ``map_rounds``)."""

    def for_frame(
        self, color: np.ndarray, depth: np.ndarray, T: np.ndarray, is_keyframe: bool, first: bool
    ) -> tuple[RoundRequest, str]:
        """A frame's round: its keyframes (coverage or overlap selection) with their poses
        as they are now, and the frame itself (colour (H, W, 3) uint8, depth (H, W) m,
        pose; inpainted, held fixed) unless it is a keyframe; returns the selection too."""
        cfg = self.cfg
        kind = round_kind(self.rounds, cfg.selection, cfg.coverage_period)
        self.rounds += 1
        kfs = self.graph.keyframes
        if kind == "coverage":
            chosen = select_by_coverage(kfs, cfg.keyframes)
        else:
            current_points = backproject(depth, self.camera, T, step=16)
            chosen = select_by_overlap(
                current_points, len(kfs), cfg.keyframes, self.graph.seen_shares, self.rng
            )
        req = RoundRequest(
            keyframes=[(i, kfs[i].T_world_cam.copy(), i > 0) for i in chosen],
            current=None if is_keyframe else (color, depth, T.copy()),
            iterations=cfg.first_iters if first else cfg.iters,
            first=first,
            grow=self.extent.take_pending(),
        )
        return req, kind

    def all_keyframes(self, iterations: int, first: bool = False) -> RoundRequest:
        """A round on every keyframe at its current pose (``first``: one that builds
        the map from nothing, staged)."""
        kfs = self.graph.keyframes
        return RoundRequest(
            keyframes=[(k, kf.T_world_cam.copy(), False) for k, kf in enumerate(kfs)],
            current=None,
            iterations=iterations,
            first=first,
            grow=None if first else self.extent.take_pending(),
        )
