"""The hybrid front-end: ORB features first, then dense alignment anchored by them.

Per frame, ORB keypoints off the dilated dynamic mask are matched to the keyframe's
and solved by RANSAC PnP on the keyframe's depth (:mod:`nidtools.slam.alignment.features`). That
pose needs no motion model, so it starts a second dense alignment when it disagrees
with the constant-velocity guess (the one that matches more of the frame is kept), and
its inliers join every Gauss-Newton step as reprojection residuals, so the dense
solution cannot slide far from what the features agree on (most useful when the
static part of the view is small: the dense terms then carry little information and
the anchors relatively more). Without a feature pose it is the dense front-end.
"""

from __future__ import annotations

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import TrackingConfig
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.alignment.features import FeatureExtractor, FeatureView, anchor_points, solve_pnp
from nidtools.slam.alignment.odometry import Anchors
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.tracking.frontends.base import FrameView, TrackResult
from nidtools.slam.tracking.frontends.dense import DenseFrontend

SAME_START_M = 0.02
SAME_START_DEG = 1.0
"""A feature pose this close to the motion guess starts no second alignment.

Tried and dropped (2026-12-22): both starts running the coarsest level and only one going
on where they settle within 5 mm / 0.3 deg (the case in 95-100% of two-start frames,
ending 2.1 mm apart at most). Alignment took 2-5 ms less per frame (tracking about 6%),
but the winner between those near-twins (overlaps within 0.001) is what the fr1/rpy crowd
follows: ATE 4.24 -> 4.64 cm (lost 4 -> 6), and over five runs with ``sigma_px`` moved by
0.1% a mean of 3.75 -> 3.92 (at 1 mm / 0.05 deg the same); the other seven bench
sequences unchanged."""


class HybridFrontend(DenseFrontend):
    """Features + dense alignment (see the module docstring); a :class:`Frontend`."""

    name = "hybrid"

    def __init__(self, camera: PinholeCamera, cfg: TrackingConfig):
        super().__init__(camera, cfg)
        self.extractor = FeatureExtractor(camera, cfg.features)
        self._features: dict[int, FeatureView] = {}

    def view(
        self,
        color_rgb: np.ndarray,
        depth_m: np.ndarray,
        dynamic: np.ndarray,
        previous: FrameView | None = None,
    ) -> FrameView:
        out = super().view(color_rgb, depth_m, dynamic, previous)
        out.parts["features"] = self.extractor.extract(color_rgb, depth_m, dynamic)
        return out

    def add_keyframe(self, k: int, kf: Keyframe, view: FrameView | None = None) -> None:
        super().add_keyframe(k, kf, view)
        if view is not None:
            self._features[k] = view.parts["features"]
        else:  # made when first tracked against (some never are, and resume adds all)
            self._features.pop(k, None)

    def keyframe_features(self, k: int) -> FeatureView:
        """The features of keyframe ``k`` (extracted from it on first use)."""
        if k not in self._features:
            kf = self.keyframes[k]
            self._features[k] = self.extractor.extract(kf.color_rgb, kf.depth_m, kf.dynamic)
        return self._features[k]

    def clear(self) -> None:
        super().clear()
        self._features.clear()

    def track(
        self,
        view: FrameView,
        k: int,
        T_world_ref: np.ndarray,
        T_world_guess: np.ndarray,
        wide: bool = False,
    ) -> TrackResult:
        if not self.cfg.prealign:
            return super().track(view, k, T_world_ref, T_world_guess)
        fc = self.cfg.features
        pnp = solve_pnp(self.keyframe_features(k), view.parts["features"], self.camera, fc)
        guess = invert_pose(T_world_ref) @ T_world_guess
        if pnp is None:
            return super().track(view, k, T_world_ref, T_world_guess, wide)
        points, px = anchor_points(pnp)
        cam = self.camera
        xy = np.stack([(px[:, 0] - cam.cx) / cam.fx, (px[:, 1] - cam.cy) / cam.fy], axis=1)
        anchors = Anchors(points, xy, fc.sigma_px / cam.fx, fc.anchor_weight)
        starts = [("motion", guess)]
        d = invert_pose(guess) @ pnp.T_ref_cur
        if (
            np.linalg.norm(d[:3, 3]) > SAME_START_M
            or rotation_angle_deg(d[None, :3, :3])[0] > SAME_START_DEG
        ):
            starts.append(("features", pnp.T_ref_cur))
        best: TrackResult | None = None
        for name, start in starts:
            res = self._align(view, k, start, anchors if len(points) else None, wide)
            out = self._result(res, T_world_ref, T_world_guess, name)
            if best is None or out.overlap > best.overlap:
                best = out
        assert best is not None
        if pnp.inliers >= 2 * fc.min_inliers and self._disagree(best.T_ref_cur, pnp.T_ref_cur):
            # Many features agree on a pose the dense terms will not settle at (on a
            # sensor whose depth and colour disagree, say): the features win.
            T = T_world_ref @ pnp.T_ref_cur
            o = self.overlap(view, k, pnp.T_ref_cur)
            best = TrackResult(T, pnp.T_ref_cur, o.share, start="features only", support=o.support)
        best.feature_inliers = pnp.inliers
        best.T_ref_cur_features = pnp.T_ref_cur
        return best

    def _disagree(self, T_a: np.ndarray, T_b: np.ndarray) -> bool:
        """Farther apart than the lost check lets a track be from its feature pose."""
        lc = self.cfg.lost
        d = invert_pose(T_a) @ T_b
        return bool(
            np.linalg.norm(d[:3, 3]) > lc.max_feature_gap_m
            or rotation_angle_deg(d[None, :3, :3])[0] > lc.max_feature_gap_deg
        )
