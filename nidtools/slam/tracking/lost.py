"""Is a tracked frame lost? Checks on one tracking result, before anything of it reaches
the trajectory, the keyframes or the map (``slam.tracking.lost``).

A frame is lost when its estimate is implausible as motion (faster or turning faster
than any camera it could be: a jump), when too little of its static part matched the
keyframe for the alignment to mean anything, or when it disagrees with a strong feature
pose (PnP on many inliers finds the camera elsewhere). The system then re-tracks it from
other hypotheses (:meth:`~nidtools.slam.system.SlamSystem.process`); the reason is what
``log.jsonl`` records.
"""

from __future__ import annotations

import numpy as np

from nidtools.config import TrackingConfig
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.tracking.frontends.base import TrackResult

DEFAULT_FRAME_S = 1 / 30
"""Time between frames when the timestamps do not tell (a 30 Hz camera)."""


def lost_reason(
    track: TrackResult,
    T_world_prev: np.ndarray | None,
    dt_s: float | None,
    cfg: TrackingConfig,
) -> str:
    """Why ``track`` is not to be trusted, or ``""`` if it is.

    Args:
        T_world_prev: (4, 4) the last trusted pose, or None (then no motion check).
        dt_s: seconds since that pose, or None (a 30 Hz frame period is assumed).
    """
    lc = cfg.lost
    if not lc.enabled:
        return ""
    T = track.T_world_cam
    if not np.all(np.isfinite(T)):
        return "diverged"
    if T_world_prev is not None:
        dt = dt_s if dt_s is not None and dt_s > 0 else DEFAULT_FRAME_S
        d = invert_pose(T_world_prev) @ T
        speed = float(np.linalg.norm(d[:3, 3])) / dt
        if speed > lc.max_speed_mps:
            return f"jump ({speed:.1f} m/s)"
        turn = float(rotation_angle_deg(d[None, :3, :3])[0]) / dt
        if turn > lc.max_turn_dps:
            return f"turn ({turn:.0f} deg/s)"
    support = track.overlap if np.isnan(track.support) else track.support
    if support < lc.min_overlap:
        return f"overlap {support:.2f}"
    strong = 2 * cfg.features.min_inliers
    if track.T_ref_cur_features is not None and track.feature_inliers >= strong:
        g = invert_pose(track.T_ref_cur_features) @ track.T_ref_cur
        gap_m = float(np.linalg.norm(g[:3, 3]))
        gap_deg = float(rotation_angle_deg(g[None, :3, :3])[0])
        if gap_m > lc.max_feature_gap_m or gap_deg > lc.max_feature_gap_deg:
            return f"features disagree ({100 * gap_m:.0f} cm, {gap_deg:.1f} deg)"
    return ""
