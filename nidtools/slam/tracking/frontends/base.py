"""The tracker seam: what :class:`~nidtools.slam.system.SlamSystem` asks of a front-end.

A front-end turns a frame into a :class:`FrameView` (whatever it aligns with: image
pyramids, features), keeps what it needs of every keyframe (its caches are its own),
tracks a view against one keyframe from a guess, and measures the relative pose of
two keyframes for the pose graph (:class:`~nidtools.slam.graph.posegraph.EdgeMeasurement`).
Everything else (the motion model, which keyframe is
the reference, keyframe insertion, lost-frame checks and recovery, the pose graph, the
map) stays in the system, so a front-end is one module plus one entry in
:data:`nidtools.slam.tracking.frontends.FRONTENDS`, chosen by ``slam.tracking.frontend``.

A front-end holds no state a checkpoint must carry: its caches are rebuilt from the
keyframes' images on resume (:meth:`Frontend.add_keyframe` again), which gives the same
values, so a resumed run continues exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.graph.posegraph import EdgeMeasurement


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
