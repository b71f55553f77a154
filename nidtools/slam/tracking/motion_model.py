"""The motion model tracking predicts each frame's pose from, and the tracker's state a
checkpoint carries (:class:`TrackerState`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nidtools.geometry import invert_pose, orthonormalize_pose, se3_exp, se3_log

RESCALE_OUTSIDE = (2 / 3, 3 / 2)
"""The last motion is rescaled to the next frame's time gap only when the gaps' ratio
lies outside this band: a frame or more dropped (``slam.pace: realtime``) or skipped, not
the timestamps' jitter, so consecutive frames keep the plain constant-velocity guess."""


class MotionModel:
    """Constant velocity: the next pose is the last one moved as between the last two,
    in time (ours): over a time gap unlike the last one (frames dropped in between), the
    motion is scaled to it, ``exp(k log(T_prev_cur))`` with ``k`` the gaps' ratio.

    Measured at ``slam.pace: realtime`` on fr1/rpy first 200 (where a fast turn with
    frames dropped lost the track): ``docs/decisions/2026-12-18-realtime-pace.md``."""

    def __init__(self) -> None:
        self.prev: np.ndarray | None = None
        """The last accepted pose (4, 4), or None."""
        self.velocity = np.eye(4)
        """(4, 4) ``T_prev_cur`` of the last two accepted poses."""
        self.prev_timestamp_s: float | None = None
        self.velocity_gap_s: float | None = None
        """Seconds between the two poses ``velocity`` is of (None: unknown)."""
        self.now_s: float | None = None
        """Timestamp of the frame being tracked (:meth:`at`), which predictions are for."""
        self.lost_run = 0
        """Frames lost in a row up to ``prev`` (:meth:`note_lost`)."""

    def at(self, timestamp_s: float) -> None:
        """The frame being tracked is of ``timestamp_s``."""
        self.now_s = timestamp_s

    @property
    def gap_s(self) -> float | None:
        """Seconds from the last accepted pose to the frame being tracked (None: unknown)."""
        prev_t, now = self.prev_timestamp_s, self.now_s
        return None if prev_t is None or now is None else now - prev_t

    def step(self) -> np.ndarray:
        """(4, 4) the motion expected from the last pose to the frame being tracked."""
        gap, now_gap = self.velocity_gap_s, self.gap_s
        if gap is None or now_gap is None or gap <= 0:
            return self.velocity
        k = now_gap / gap
        if RESCALE_OUTSIDE[0] <= k <= RESCALE_OUTSIDE[1] or k <= 0:
            return self.velocity
        return se3_exp(k * se3_log(self.velocity))

    def predict(self) -> np.ndarray:
        """(4, 4) guess of the pose of the frame being tracked (world frame)."""
        assert self.prev is not None, "no pose tracked yet"
        return orthonormalize_pose(self.prev @ self.step())

    def note_lost(self, lost: bool) -> None:
        """After a pose is accepted: whether its frame was lost. From the second lost
        frame in a row the model holds the camera still (ours; ORB-SLAM too drops its
        velocity once lost). A lost frame's pose is the model's own guess, and a velocity
        carried through many of them runs the track away (a realtime run on fr1/rpy with
        pasted people: 235 cm after 90 lost frames), where a held pose stays near where
        the camera was, and where it may come back to be found. One lost frame alone
        keeps the velocity: a glitch in a turn (holding from the first cost the offline
        crowd on fr1/rpy from 600 2.35 -> 3.57 cm ATE)."""
        self.lost_run = self.lost_run + 1 if lost else 0
        if self.lost_run >= 2:
            self.velocity = np.eye(4)
            self.velocity_gap_s = None

    def accept(self, T_world_cam: np.ndarray, timestamp_s: float | None = None) -> None:
        """Record a tracked pose."""
        if self.prev is not None:
            self.velocity = orthonormalize_pose(invert_pose(self.prev) @ T_world_cam)
            prev_t = self.prev_timestamp_s
            self.velocity_gap_s = (
                None if timestamp_s is None or prev_t is None else timestamp_s - prev_t
            )
        self.prev = T_world_cam.copy()
        self.prev_timestamp_s = timestamp_s


@dataclass
class TrackerState:
    ref_keyframe: int
    prev: np.ndarray | None
    """The last tracked pose (4, 4), or None."""
    velocity: np.ndarray
    """(4, 4) relative motion of the last two poses (the constant-velocity model)."""
    prev_timestamp_s: float | None = None
    """Timestamp of the last tracked frame (the lost check's speed); None in
    checkpoints that predate it."""
    velocity_gap_s: float | None = None
    """Seconds ``velocity`` spans (the motion model's time scaling); None in checkpoints
    that predate it."""
    lost_run: int = 0
    """Frames lost in a row up to ``prev`` (the motion model holds from the second); 0
    in checkpoints that predate it."""
