"""Keyframes: the frames the map is trained on, and the rule that picks them.

This is the static-scene rule of the slam core (overlap with the last keyframe, and
a maximum interval); the dynamic-scene work replaces it with the paper's
mask-guided rule ``R_d + R_o < tau2``.
"""

from __future__ import annotations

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
    valid_flat: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.valid_flat = np.flatnonzero(self.depth_m.reshape(-1) > 0)


def needs_keyframe(overlap: float, frames_since_last: int, cfg: KeyframeConfig) -> bool:
    """Insert when the overlap with the last keyframe dropped or too long has passed."""
    return overlap < cfg.min_overlap or frames_since_last >= cfg.max_interval


def overlap_share(
    points_world: np.ndarray, kf: Keyframe, camera: PinholeCamera, margin_m: float = 0.1
) -> float:
    """Share of world points (N, 3) that ``kf`` sees: in its image, in front, not hidden
    behind the depth it measured (plus ``margin_m``)."""
    if len(points_world) == 0:
        return 0.0
    T = kf.T_world_cam
    p = (points_world - T[:3, 3]) @ T[:3, :3]
    z = p[:, 2]
    ok = z > 0.05
    zs = np.where(ok, z, 1.0)
    u = np.rint(camera.fx * p[:, 0] / zs + camera.cx).astype(np.int64)
    v = np.rint(camera.fy * p[:, 1] / zs + camera.cy).astype(np.int64)
    ok &= (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    d = np.zeros(len(p), np.float32)
    d[ok] = kf.depth_m[v[ok], u[ok]]
    ok &= (d > 0) & (z < d + margin_m)
    return float(ok.mean())


def backproject(
    depth_m: np.ndarray, camera: PinholeCamera, T_world_cam: np.ndarray, step: int = 8
) -> np.ndarray:
    """(N, 3) world points of every ``step``-th pixel with valid depth."""
    d = depth_m[::step, ::step]
    v, u = np.nonzero(d > 0)
    z = d[v, u].astype(np.float64)
    u = u * step
    v = v * step
    p = np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], axis=1)
    return p @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]


def select_keyframes(
    current_points: np.ndarray,
    keyframes: list[Keyframe],
    k: int,
    camera: PinholeCamera,
    rng: np.random.Generator,
) -> list[int]:
    """Indices of up to ``k`` keyframes for a mapping round: random among those that
    overlap the current view (NICE-SLAM's overlap strategy), the newest always in."""
    if not keyframes or k <= 0:
        return []
    newest = len(keyframes) - 1
    sample = (
        current_points[rng.integers(0, len(current_points), 200)]
        if len(current_points)
        else current_points
    )
    overlapping = [i for i in range(newest) if overlap_share(sample, keyframes[i], camera) > 0.05]
    rest = (
        list(rng.choice(overlapping, min(k - 1, len(overlapping)), replace=False))
        if overlapping
        else []
    )
    return sorted({newest, *[int(i) for i in rest]})
