"""Keyframes: the frames the map is trained on, the rule that inserts them and the
rule that picks them for a mapping round (paper, Method B).

Insertion (mask-guided): a tracked frame joins when ``R_d + R_o < tau2``, with
``R_d`` the share of the frame under the dynamic mask and ``R_o`` the share of its
valid static pixels that reproject inside the last keyframe with consistent depth.
Frames full of moving objects are kept out (their inpainting is least reliable),
frames that see new parts of the scene are let in; without dynamic objects this is
the overlap rule. Ours: a frame whose ``R_o`` falls below ``min_static_overlap`` joins
whatever its ``R_d``, since in a crowd the paper's rule would otherwise leave frames
tracked against a keyframe they hardly overlap (see :class:`KeyframeConfig`).

Selection: the paper alternates a coverage-based round (the keyframes that together
cover the largest scene area) with several overlap-based rounds (random keyframes
that overlap the current frame), periodically.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import KeyframeConfig


@dataclass
class Keyframe:
    """A stored frame.

    Attributes:
        frame: index of the frame in frames.h5.
        timestamp_s: its timestamp.
        color_rgb: (H, W, 3) uint8.
        depth_m: (H, W) float32, 0 where invalid or dynamic (what the map may learn from).
        T_world_cam: (4, 4) float64, refined by mapping.
    """

    frame: int
    timestamp_s: float
    color_rgb: np.ndarray
    depth_m: np.ndarray
    T_world_cam: np.ndarray
    dynamic_share: float = 0.0
    dynamic: np.ndarray | None = None
    """(H, W) bool mask of its moving objects, or None."""
    voxels: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    """Keys of the coverage voxels its points fall in (for coverage-based selection)."""


COVERAGE_VOXEL_M = 0.2


def coverage_voxels(points_world: np.ndarray, voxel_m: float = COVERAGE_VOXEL_M) -> np.ndarray:
    """Sorted unique int64 keys of the voxels that world points (N, 3) fall in."""
    if len(points_world) == 0:
        return np.zeros(0, np.int64)
    ijk = np.floor(points_world / voxel_m).astype(np.int64) + (1 << 20)
    return np.unique((ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2])


def needs_keyframe(
    dynamic_share: float, overlap: float, frames_since_last: int, cfg: KeyframeConfig
) -> bool:
    """The insertion rule of ``cfg.strategy`` (see the module docstring).

    Args:
        dynamic_share: R_d, share of the frame's pixels under the dynamic mask.
        overlap: R_o, share of its valid static pixels seen by the last keyframe.
        frames_since_last: frames since the last keyframe was inserted.
    """
    if cfg.strategy == "every":
        return frames_since_last >= cfg.every_n
    stale = frames_since_last >= cfg.max_interval and dynamic_share <= cfg.max_dynamic_share
    if cfg.strategy == "overlap":
        return overlap < cfg.tau2 or stale
    # The floor on the static overlap keeps a crowd from starving the keyframes.
    return dynamic_share + overlap < cfg.tau2 or overlap < cfg.min_static_overlap or stale


def round_kind(round_index: int, selection: str, period: int) -> str:
    """``coverage`` or ``overlap`` for mapping round ``round_index`` (0-based):
    with ``alternate``, a coverage round opens every period of ``period`` rounds."""
    if selection != "alternate":
        return selection
    return "coverage" if round_index % max(period, 1) == 0 else "overlap"


def select_by_coverage(keyframes: list[Keyframe], k: int) -> list[int]:
    """Up to ``k`` keyframes that together cover the most voxels (greedy set cover),
    the newest always in."""
    if not keyframes or k <= 0:
        return []
    chosen = [len(keyframes) - 1]
    covered = keyframes[-1].voxels
    candidates = set(range(len(keyframes) - 1))
    while len(chosen) < k and candidates:
        gains = {
            i: np.setdiff1d(keyframes[i].voxels, covered, assume_unique=True).size
            for i in candidates
        }
        best = max(gains, key=lambda i: (gains[i], -i))
        if gains[best] == 0:
            break
        chosen.append(best)
        covered = np.union1d(covered, keyframes[best].voxels)
        candidates.remove(best)
    return sorted(chosen)


OVERLAP_MARGIN_M = 0.1
"""How far behind a keyframe's measured depth a point may lie and still count as seen
by it (the overlap test: :meth:`PinholeCamera.sees <nidtools.camera.PinholeCamera.sees>`
with the keyframe's depth and this margin)."""


def backproject(
    depth_m: np.ndarray, camera: PinholeCamera, T_world_cam: np.ndarray, step: int = 8
) -> np.ndarray:
    """(N, 3) world points of every ``step``-th pixel with valid depth."""
    d = depth_m[::step, ::step]
    v, u = np.nonzero(d > 0)
    z = d[v, u].astype(np.float64)
    p = camera.backproject(u * step, v * step, z)
    return p @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]


def select_by_overlap(
    current_points: np.ndarray,
    n_keyframes: int,
    k: int,
    seen_shares: Callable[[np.ndarray, int], np.ndarray],
    rng: np.random.Generator,
) -> list[int]:
    """Indices of up to ``k`` of ``n_keyframes`` keyframes for a mapping round: random
    among those that overlap the current view (NICE-SLAM's overlap strategy), the newest
    always in. ``seen_shares(points, n)`` gives the (n,) share of world points that each
    of the first ``n`` keyframes sees (:meth:`KeyframeGraph.seen_shares
    <nidtools.slam.graph.keyframe_graph.KeyframeGraph.seen_shares>`)."""
    if n_keyframes == 0 or k <= 0:
        return []
    newest = n_keyframes - 1
    sample = (
        current_points[rng.integers(0, len(current_points), 200)]
        if len(current_points)
        else current_points
    )
    overlapping = [int(i) for i in np.flatnonzero(seen_shares(sample, newest) > 0.05)]
    rest = (
        list(rng.choice(overlapping, min(k - 1, len(overlapping)), replace=False))
        if overlapping
        else []
    )
    return sorted({newest, *[int(i) for i in rest]})
