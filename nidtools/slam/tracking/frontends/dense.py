"""The dense front-end: coarse-to-fine RGB-D alignment of each frame to a keyframe.

Hundreds of Adam steps on a rendering loss from a constant-velocity guess (NICE-SLAM)
are slow on a CPU and fragile under fast rotation. So each frame is aligned by
Gauss-Newton on point-to-plane and photometric residuals (:mod:`nidtools.slam.alignment.odometry`)
to its reference keyframe, whose pose the pose graph keeps refining; optional neural
steps against the map follow in the system (``slam.tracking.neural_iters``).

Measured on TUM fr1/rpy, 200 frames (ATE RMSE with ``nid evaluate`` defaults):
frame-to-frame alignment 3.4 cm, frame-to-keyframe 2.7 cm; adding 5 neural steps
made it 3.1 cm, so they are off by default.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import TrackingConfig
from nidtools.geometry import invert_pose, orthonormalize_pose
from nidtools.slam.alignment.odometry import AlignConfig, AlignResult, Anchors, align
from nidtools.slam.alignment.pyramid import Level, build_pyramid
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.tracking.frontends.base import EdgeMeasurement, FrameView, Overlap, TrackResult

PYRAMID_CACHE = 12
"""Keyframe pyramids kept for re-use (4.0 MB each at 640x480). A new keyframe is aligned
to its loop candidates, older keyframes that see it, not only the last few: with 6 kept,
52 pyramids were rebuilt on fr1/rpy from 600 (18 keyframes) and 99 on the crowd from 600
(37 keyframes), 3-4 ms each; with 12, 5 and 47 (with 24, 5 and 33)."""


class DenseFrontend:
    """Dense RGB-D alignment (see the module docstring); a :class:`Frontend`."""

    name = "dense"

    def __init__(self, camera: PinholeCamera, cfg: TrackingConfig):
        self.camera = camera
        self.cfg = cfg
        self.align_cfg = AlignConfig.from_tracking(cfg)
        self.levels = cfg.pyramid_levels
        """Pyramid levels aligned, finest first; ``wide`` adds ``cfg.wide_levels``
        coarser ones (every pyramid has them: levels are independent of coarser ones)."""
        probe = [0] * (len(cfg.iterations) - 1) + [1]
        self._probe_cfg = replace(self.align_cfg, iterations=tuple(probe))
        self.keyframes: dict[int, Keyframe] = {}
        self._pyramids: OrderedDict[int, list[Level]] = OrderedDict()

    # ------------------------------------------------------------------ views
    def pyramid(
        self,
        color_rgb: np.ndarray,
        depth_m: np.ndarray,
        dynamic: np.ndarray | None = None,
        same_color: list[Level] | None = None,
    ) -> list[Level]:
        return build_pyramid(
            color_rgb,
            depth_m,
            self.camera,
            self.levels + self.cfg.wide_levels,
            self.cfg.first_level,
            dynamic,
            same_color,
        )

    def view(
        self,
        color_rgb: np.ndarray,
        depth_m: np.ndarray,
        dynamic: np.ndarray,
        previous: FrameView | None = None,
    ) -> FrameView:
        # A larger mask changes depth only: the previous view's intensities still hold.
        same = None if previous is None else previous.parts["pyramid"]
        return FrameView({"pyramid": self.pyramid(color_rgb, depth_m, dynamic, same)})

    def add_keyframe(self, k: int, kf: Keyframe, view: FrameView | None = None) -> None:
        self.keyframes[k] = kf
        if view is not None:
            self._cache(k, view.parts["pyramid"])

    def clear(self) -> None:
        self.keyframes.clear()
        self._pyramids.clear()

    def _cache(self, k: int, pyramid: list[Level]) -> None:
        self._pyramids[k] = pyramid
        self._pyramids.move_to_end(k)
        while len(self._pyramids) > PYRAMID_CACHE:
            self._pyramids.popitem(last=False)

    def keyframe_pyramid(self, k: int) -> list[Level]:
        """The pyramid of keyframe ``k`` (cached, least recently used out)."""
        if k in self._pyramids:
            self._pyramids.move_to_end(k)
            return self._pyramids[k]
        kf = self.keyframes[k]
        pyr = self.pyramid(kf.color_rgb, kf.depth_m, kf.dynamic)
        self._cache(k, pyr)
        return pyr

    # --------------------------------------------------------------- tracking
    def _align(
        self,
        view: FrameView,
        k: int,
        T_ref_cur: np.ndarray,
        anchors: Anchors | None = None,
        wide: bool = False,
    ) -> AlignResult:
        n = self.levels + (self.cfg.wide_levels if wide else 0)
        ref, cur = self.keyframe_pyramid(k)[:n], view.parts["pyramid"][:n]
        return align(ref, cur, T_ref_cur, self.align_cfg, anchors)

    def track(
        self,
        view: FrameView,
        k: int,
        T_world_ref: np.ndarray,
        T_world_guess: np.ndarray,
        wide: bool = False,
    ) -> TrackResult:
        if not self.cfg.prealign:  # the neural steps alone move the pose (in the system)
            T_ref_cur = orthonormalize_pose(invert_pose(T_world_ref) @ T_world_guess)
            o = self.overlap(view, k, T_ref_cur)
            return TrackResult(T_world_guess, T_ref_cur, o.share, support=o.support)
        res = self._align(view, k, invert_pose(T_world_ref) @ T_world_guess, wide=wide)
        return self._result(res, T_world_ref, T_world_guess)

    @staticmethod
    def _result(
        res: AlignResult, T_world_ref: np.ndarray, T_world_guess: np.ndarray, start: str = "motion"
    ) -> TrackResult:
        T, hessian = T_world_ref @ res.T_ref_cur, res.hessian
        if np.all(np.isfinite(T)):  # (a non-finite one would fail the SVD)
            T = orthonormalize_pose(T)
        else:
            T, hessian = T_world_guess, None
        T_ref_cur = orthonormalize_pose(invert_pose(T_world_ref) @ T)
        return TrackResult(
            T, T_ref_cur, res.inlier_share, hessian, start=start, support=res.support
        )

    def overlap(self, view: FrameView, k: int, T_ref_cur: np.ndarray) -> Overlap:
        # One alignment step at the pose measures it (the step itself is not kept).
        n = self.levels
        ref, cur = self.keyframe_pyramid(k)[:n], view.parts["pyramid"][:n]
        res = align(ref, cur, T_ref_cur, self._probe_cfg)
        return Overlap(res.inlier_share, res.support)

    def relative_pose(self, a: int, b: int, T_a_b_guess: np.ndarray) -> EdgeMeasurement | None:
        # The configured levels only: with the wide ones too, the crowd on fr1/rpy (first
        # 200, offline) went 3.31 -> 3.75 cm ATE. And their full iterations: 3 rather
        # than 6 at the finest level took it to 3.54 cm (a fourth frame lost) and the
        # synthetic rooms 0.19-0.32 -> 0.21-0.37 cm. Without the coarsest level's 12
        # (0, 8, 6), over ten start frames (bench/bench_spread.py): the crowd from 600
        # 2.88 -> 3.42 cm, the first 200 3.58 -> 3.71 with 10 -> 24 frames lost.
        n = self.levels
        pa, pb = self.keyframe_pyramid(a)[:n], self.keyframe_pyramid(b)[:n]
        res = align(pa, pb, T_a_b_guess, self.align_cfg)
        if res.hessian is None:
            return None
        if not (np.isfinite(res.T_ref_cur).all() and np.isfinite(res.hessian).all()):
            return None  # a diverged alignment is no measurement (it crashed the graph)
        return EdgeMeasurement(res.T_ref_cur, res.hessian, res.inlier_share)
