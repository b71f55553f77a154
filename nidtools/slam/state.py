"""What a checkpoint carries of the slam system (:class:`SystemState`): below the system
that makes it and the checkpoint file that stores it (:mod:`nidtools.slam.run.checkpoint`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nidtools.slam.graph.bundle import BundleState
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.graph.posegraph import Edge
from nidtools.slam.tracking.motion_model import TrackerState

__all__ = ["MAP_STATE_KEYS", "SystemState", "TrackerState"]


MAP_STATE_KEYS = ("map", "map_geometry", "optimizer", "map_rng", "map_generator")
"""The state entries the map server owns (:meth:`MapServer.state
<nidtools.slam.mapping.map_server.MapServer.state>`)."""


@dataclass
class SystemState:
    """Everything :class:`~nidtools.slam.system.SlamSystem` needs to continue exactly
    (the ``state`` entry of the layout above, as numpy)."""

    map: dict
    """The map server's entries, :data:`MAP_STATE_KEYS` (torch state dicts as they are)."""
    keyframes: list[Keyframe]
    poses: dict[int, np.ndarray]
    frame_refs: dict[int, tuple[int, np.ndarray]]
    edges: list[Edge]
    last_tracked: int | None
    view_depths: dict[int, np.ndarray]
    view_depth_stride: int
    tracker: TrackerState
    last_keyframe_frame: int
    next_frame: int
    map_rounds: int
    finalized: bool
    rng: dict
    torch_generator: torch.Tensor
    bundle: BundleState | None = None
