"""The tracker seam: what :class:`~nidtools.slam.system.SlamSystem` asks of a front-end.

A front-end turns a frame into a :class:`FrameView` (whatever it aligns with: image
pyramids, features), keeps what it needs of every keyframe (its caches are its own),
tracks a view against one keyframe from a guess, and measures the relative pose of
two keyframes for the pose graph. Everything else (the motion model, which keyframe is
the reference, keyframe insertion, lost-frame checks and recovery, the pose graph, the
map) stays in the system, so a front-end is one module plus one entry in
:data:`nidtools.slam.frontends.FRONTENDS`, chosen by ``slam.tracking.frontend``.

A front-end holds no state a checkpoint must carry: its caches are rebuilt from the
keyframes' images on resume (:meth:`Frontend.add_keyframe` again), which gives the same
values, so a resumed run continues exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from nidtools.geometry import invert_pose, orthonormalize_pose, se3_exp, se3_log
from nidtools.slam.keyframes import Keyframe


@dataclass
class FrameView:
    """What a front-end aligns a frame with (built by :meth:`Frontend.view`).

    Attributes:
        parts: the front-end's own per-frame data (dense pyramid, features, ...).
    """

    parts: dict[str, Any] = field(default_factory=dict)


@dataclass
class TrackResult:
    """A frame tracked against one keyframe.

    Attributes:
        T_world_cam: (4, 4) the frame's pose.
        T_ref_cur: (4, 4) the same pose relative to the keyframe (what was measured).
        overlap: R_o, share of the frame's valid static pixels matched in the keyframe.
        support: the same share without the pixels on the keyframe's depth edges (see
            :class:`Overlap`); NaN when the front-end cannot say (``overlap`` is used).
        hessian: (6, 6) information of ``T_ref_cur`` (left perturbation, xi = (rho,
            phi)), or None when the front-end has none.
        feature_inliers: inliers of a feature pose against the keyframe (0: none).
        T_ref_cur_features: (4, 4) that feature pose, or None.
        start: which guess the final estimate started from (``motion``, ``features``).
    """

    T_world_cam: np.ndarray
    T_ref_cur: np.ndarray
    overlap: float
    hessian: np.ndarray | None = None
    feature_inliers: int = 0
    T_ref_cur_features: np.ndarray | None = None
    start: str = "motion"
    neural_loss: float | None = None
    support: float = float("nan")


@dataclass(frozen=True)
class Overlap:
    """How much of a frame, at a pose, the keyframe matches.

    Attributes:
        share: R_o, share of the frame's valid static pixels matched in the keyframe
            (the keyframe rules read it).
        support: the same share without the pixels that land on the keyframe's depth
            edges (depth but no normal), which take most of a small image: unlike
            ``share`` it does not fall as the image shrinks. Pixels outside the keyframe
            or on its holes and movers still count as unmatched. The lost check reads it
            (the keyframe rules read ``share``: the floor on ``support`` took the crowd
            stand-in from 2.35 to 4.34 cm ATE on ``bench/crowd.py``'s fr1/rpy-from-600).
    """

    share: float
    support: float


@dataclass
class EdgeMeasurement:
    """The relative pose of two keyframes, measured for the pose graph.

    Attributes:
        T_a_b: (4, 4) keyframe b in keyframe a's frame.
        hessian: (6, 6) its information (as :attr:`TrackResult.hessian`).
        inlier_share: share of b's valid pixels matched in a.
    """

    T_a_b: np.ndarray
    hessian: np.ndarray
    inlier_share: float


class Frontend(Protocol):
    """A tracker (see the module docstring)."""

    def view(
        self,
        color_rgb: np.ndarray,
        depth_m: np.ndarray,
        dynamic: np.ndarray,
        previous: FrameView | None = None,
    ) -> FrameView:
        """The view of a frame: colour (H, W, 3) uint8, depth (H, W) float32 metres with
        dynamic pixels already 0, dynamic (H, W) bool. ``previous``: a view of the same
        frame under a smaller mask, whose work may be reused."""
        ...

    def add_keyframe(self, k: int, kf: Keyframe, view: FrameView | None = None) -> None:
        """Keyframe ``k`` joined (``view``: its frame's view if at hand, else it is made
        from the keyframe's images when first needed)."""
        ...

    def clear(self) -> None:
        """Forget every keyframe (before a restore adds them again)."""
        ...

    def track(
        self,
        view: FrameView,
        k: int,
        T_world_ref: np.ndarray,
        T_world_guess: np.ndarray,
        wide: bool = False,
    ) -> TrackResult:
        """Pose of a frame aligned to keyframe ``k`` (at ``T_world_ref``), from a guess;
        ``wide``: the guess may be far off (frames were dropped before this one), so a
        wider basin is worth its cost (``slam.tracking.wide_levels``)."""
        ...

    def overlap(self, view: FrameView, k: int, T_ref_cur: np.ndarray) -> Overlap:
        """The overlap of a frame at a given pose relative to keyframe ``k``, without
        moving it."""
        ...

    def relative_pose(self, a: int, b: int, T_a_b_guess: np.ndarray) -> EdgeMeasurement | None:
        """Keyframe ``b`` aligned to keyframe ``a`` from a guess; None if it failed."""
        ...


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
