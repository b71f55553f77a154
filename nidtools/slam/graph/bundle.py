"""Bundle adjustment of keyframe poses on ORB landmarks (GTSAM): over every keyframe
after the last frame (``slam.bundle.at: end``, the ``bonn`` preset), or over a window
after each new keyframe joins the pose graph (``keyframes``).

Dense alignment measures each keyframe against its neighbours with a Hessian from
thousands of pixels, so the pose graph trusts those edges; on a sensor whose depth and
colour disagree (Bonn RGB-D Dynamic: auto-exposure, 3-4 m depth) they carry a bias that
the graph keeps. ORB keypoints matched across keyframes give a second, independent
measurement of the same poses: a landmark seen by several keyframes ties them all, and
its reprojections do not depend on the sensor's exposure or depth bias (RANSAC PnP of
one keyframe against another stays within 0.3-0.5 degrees of the ground truth on the
Bonn crowd where dense alignment errs by 1 degree, ``docs/decisions``).

Per new keyframe (all of them at once with ``end``):

1. its features (ORB, off the dilated dynamic mask, :mod:`nidtools.slam.alignment.features`) are
   matched against those of the last ``span`` keyframes and the loop candidates of the
   pose graph; a pair's matches count only as inliers of a RANSAC PnP that agrees with
   where the graph puts the two keyframes (``max_gap_m``, ``max_gap_deg``);
2. inlier matches join landmarks: a feature matched to one that already has a landmark
   becomes its observation, two new ones make a new landmark at the older keyframe's
   back-projected point;
3. Levenberg-Marquardt over the last ``window`` keyframes' poses and every landmark
   they see, the other keyframes that see those landmarks held fixed (keyframe 0 is
   always fixed: it anchors the world). Each observation is a stereo factor with a
   virtual baseline (the keypoint and its depth, as ORB-SLAM2 treats RGB-D), with the
   keypoint's noise ``sigma_px`` and the sensor's depth noise
   (:data:`~nidtools.camera.DEPTH_NOISE_MODEL` times ``depth_noise``), or a plain
   projection factor where the keypoint has no depth, all with a Huber kernel;
4. the keyframes move to the solution, unless one moved more than ``max_move_m`` /
   ``max_move_deg`` (then nothing moves: a wrong association is likelier than such a
   correction), and every pose-graph edge between two poses of the problem takes the
   solution's relative pose as its measurement, so that the graph's later steps keep
   what the features found instead of pulling the keyframes back.

The landmarks (positions and each keyframe's feature-to-landmark ids) are state a
checkpoint carries; the features are rebuilt from the keyframes' images on resume.
Shapes: keypoints (N, 2) pixels of the full image; points (N, 3) metres, world frame
unless named ``_cam``; poses (4, 4) ``T_world_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nidtools.camera import PinholeCamera, depth_sigma_m
from nidtools.config import BundleConfig, FeatureConfig
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.alignment.features import (
    FeatureExtractor,
    FeatureView,
    pose_from_rvec,
    ransac_pnp,
)
from nidtools.slam.graph.posegraph import Edge

CHI2_2DOF, CHI2_3DOF = 5.991, 7.815
"""95% bounds of a squared whitened residual with 2 and 3 degrees of freedom: past them an
observation is an outlier (after the first solve; the second solve leaves it out)."""

VIRTUAL_BASELINE_M = 0.08
"""Baseline of the virtual right camera a depth measurement becomes (a Kinect's
projector-to-camera distance); the stereo factor's right-image noise is set from the
depth noise, so the choice only fixes the units."""


@dataclass
class BundleState:
    """What a checkpoint stores of the bundle (:meth:`LocalBundle.state`).

    Attributes:
        landmark_ids: per keyframe, (N_k,) int64 landmark id of each of its features in
            extraction order (-1: none).
        points_world: (L, 3) float64 landmark positions.
    """

    landmark_ids: list[np.ndarray] = field(default_factory=list)
    points_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    finalized: bool = False
    """Whether the adjustment over every keyframe after the last frame has run."""


@dataclass
class BundleResult:
    """One adjustment: which keyframes moved and how the graph's edges changed."""

    moved: list[int]
    """Keyframes whose poses were replaced."""
    landmarks: int
    """Landmarks in the problem."""
    observations: int
    rejected: str = ""
    """Why the solution was not applied (empty: it was)."""


def _pose3_information(info_rho_phi: np.ndarray) -> np.ndarray:
    """A (6, 6) information of twists ``(rho, phi)`` (:mod:`nidtools.slam.graph.posegraph`) in
    GTSAM's ``Pose3`` tangent order ``(phi, rho)``; both are right perturbations."""
    order = [3, 4, 5, 0, 1, 2]
    return info_rho_phi[np.ix_(order, order)]


class LocalBundle:
    """Keyframe features, landmarks and the windowed adjustment (see the module doc)."""

    def __init__(self, camera: PinholeCamera, cfg: BundleConfig, features: FeatureConfig):
        self.camera = camera
        self.cfg = cfg
        self.feature_cfg = features
        self.extractor = FeatureExtractor(camera, features)
        self._features: dict[int, FeatureView] = {}
        self.landmark_ids: list[np.ndarray] = []
        self.points_world = np.zeros((0, 3))
        self.finalized = False

    # ------------------------------------------------------------------ state
    def state(self) -> BundleState:
        return BundleState(
            [ids.copy() for ids in self.landmark_ids], self.points_world.copy(), self.finalized
        )

    def restore(self, state: BundleState) -> None:
        self._features.clear()
        self.landmark_ids = [np.asarray(ids, np.int64).copy() for ids in state.landmark_ids]
        self.points_world = np.asarray(state.points_world, np.float64).reshape(-1, 3).copy()
        self.finalized = bool(state.finalized)

    def features(self, k: int, keyframes) -> FeatureView:
        """The features of keyframe ``k`` (extracted from its images on first use)."""
        if k not in self._features:
            kf = keyframes[k]
            self._features[k] = self.extractor.extract(kf.color_rgb, kf.depth_m, kf.dynamic)
        return self._features[k]

    # -------------------------------------------------------------- a keyframe
    @property
    def associated(self) -> int:
        """Keyframes associated so far (0 .. associated - 1)."""
        return len(self.landmark_ids)

    def associate(self, new: int, keyframes, candidates: list[int]) -> None:
        """Join keyframe ``new``'s features to landmarks through its PnP inliers against
        ``candidates`` (older keyframe indices, newest first)."""
        while len(self.landmark_ids) <= new:  # (keyframe 0 joins with the first match)
            k = len(self.landmark_ids)
            self.landmark_ids.append(np.full(len(self.features(k, keyframes)), -1, np.int64))
        for j in candidates:
            self._associate(j, new, keyframes)

    def adjust(
        self, window: list[int], keyframes, edges: list[Edge], rewrite_edges: bool = True
    ) -> BundleResult:
        """Adjust the poses of ``window`` (keyframe 0 never moves) and the landmarks they
        see, the other keyframes that see them held; apply the solution to ``keyframes``
        and, with ``rewrite_edges``, to the measurements of ``edges`` between the
        problem's poses (in place)."""
        return self._adjust([k for k in window if k != 0], keyframes, edges, rewrite_edges)

    def _associate(self, j: int, new: int, keyframes) -> None:
        """Join the PnP inliers of keyframe ``new`` against keyframe ``j`` to landmarks."""
        fc, cam = self.feature_cfg, self.camera
        fj, fn = self.features(j, keyframes), self.features(new, keyframes)
        pnp = ransac_pnp(fj, fn, cam, fc)
        if pnp is None:
            return
        i_j, i_n, inl = pnp.i_ref, pnp.i_cur, pnp.inliers
        T_new_j = pose_from_rvec(pnp.rvec, pnp.tvec)
        T_graph = invert_pose(keyframes[new].T_world_cam) @ keyframes[j].T_world_cam
        d = invert_pose(T_graph) @ T_new_j
        if (
            not np.all(np.isfinite(d))
            or np.linalg.norm(d[:3, 3]) > self.cfg.max_gap_m
            or rotation_angle_deg(d[None, :3, :3])[0] > self.cfg.max_gap_deg
        ):
            return  # features and graph disagree: an ambiguous pair, not a measurement
        ids_j, ids_n = self.landmark_ids[j], self.landmark_ids[new]
        seen_in_new = set(ids_n[ids_n >= 0].tolist())
        fresh = []
        for a, b in zip(i_j[inl], i_n[inl], strict=True):
            lj, ln = int(ids_j[a]), int(ids_n[b])
            if lj >= 0:
                if ln < 0 and lj not in seen_in_new:
                    ids_n[b] = lj
                    seen_in_new.add(lj)
            elif ln < 0:
                fresh.append((a, b))
        if fresh:
            a_idx = np.array([a for a, _ in fresh])
            b_idx = np.array([b for _, b in fresh])
            T = keyframes[j].T_world_cam
            pts = fj.points_cam[a_idx].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
            first = len(self.points_world)
            self.points_world = np.concatenate([self.points_world, pts])
            new_ids = np.arange(first, first + len(fresh))
            ids_j[a_idx] = new_ids
            ids_n[b_idx] = new_ids

    # ------------------------------------------------------------- the solve
    def _observations(self, window: list[int]) -> list[tuple[int, int, int]]:
        """(keyframe, feature, landmark) of every keyframe's observation of a landmark
        that a keyframe of ``window`` sees, landmarks seen twice or more only."""
        if len(self.points_world) == 0:
            return []
        lms = np.unique(np.concatenate([self.landmark_ids[k] for k in window]))
        member = np.zeros(len(self.points_world), bool)
        member[lms[lms >= 0]] = True
        obs: list[tuple[int, int, int]] = []
        for k, ids in enumerate(self.landmark_ids):
            f = np.flatnonzero((ids >= 0) & member[np.maximum(ids, 0)])
            obs += [(k, int(i), int(ids[i])) for i in f]
        counts = np.bincount([o[2] for o in obs], minlength=len(self.points_world))
        return [o for o in obs if counts[o[2]] >= 2]

    def _adjust(
        self, window: list[int], keyframes, edges: list[Edge], rewrite_edges: bool
    ) -> BundleResult:
        import gtsam
        from gtsam.symbol_shorthand import L, X

        cfg, cam = self.cfg, self.camera
        obs = self._observations(window) if window else []
        per_kf = np.bincount([o[0] for o in obs], minlength=len(keyframes))
        # A keyframe that sees too few landmarks is held: its pose would follow noise.
        moving = [k for k in window if per_kf[k] >= cfg.min_keyframe_observations]
        if not moving or len(obs) < cfg.min_observations:
            return BundleResult([], 0, len(obs), f"{len(obs)} observations")
        in_window = set(moving)
        poses = sorted({o[0] for o in obs} | in_window)
        values = gtsam.Values()
        anchors = []
        anchor = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
        for k in poses:
            pose = gtsam.Pose3(keyframes[k].T_world_cam)
            values.insert(X(k), pose)
            if k not in in_window:
                anchors.append(gtsam.PriorFactorPose3(X(k), pose, anchor))
        if not anchors:  # the oldest moving keyframe anchors the problem
            k0 = moving[0]
            anchors.append(
                gtsam.PriorFactorPose3(X(k0), gtsam.Pose3(keyframes[k0].T_world_cam), anchor)
            )
        huber = gtsam.noiseModel.mEstimator.Huber.Create(cfg.huber)
        stereo_cal = gtsam.Cal3_S2Stereo(cam.fx, cam.fy, 0.0, cam.cx, cam.cy, VIRTUAL_BASELINE_M)
        mono_cal = gtsam.Cal3_S2(cam.fx, cam.fy, 0.0, cam.cx, cam.cy)
        mono_noise = gtsam.noiseModel.Robust.Create(
            huber, gtsam.noiseModel.Isotropic.Sigma(2, cfg.sigma_px)
        )
        bf = cam.fx * VIRTUAL_BASELINE_M
        factors: list[tuple[Any, float]] = []  # (factor, chi2 bound) per observation
        for k, i, lm in obs:
            fv = self.features(k, keyframes)
            u, v = (float(c) for c in fv.keypoints_px[i])
            f: Any
            if fv.has_depth[i]:
                z = float(fv.points_cam[i, 2])
                sigma_z = cfg.depth_noise * float(depth_sigma_m(z))
                sigma_right = float(np.hypot(cfg.sigma_px, bf * sigma_z / (z * z)))
                noise = gtsam.noiseModel.Robust.Create(
                    huber,
                    gtsam.noiseModel.Diagonal.Sigmas(
                        np.array([cfg.sigma_px, sigma_right, cfg.sigma_px])
                    ),
                )
                measured = gtsam.StereoPoint2(u, u - bf / z, v)
                f = gtsam.GenericStereoFactor3D(measured, noise, X(k), L(lm), stereo_cal)
                factors.append((f, CHI2_3DOF))
            else:
                f = gtsam.GenericProjectionFactorCal3_S2(
                    gtsam.Point2(u, v), mono_noise, X(k), L(lm), mono_cal
                )
                factors.append((f, CHI2_2DOF))
        used = sorted({o[2] for o in obs})
        for lm in used:
            values.insert(L(lm), gtsam.Point3(*self.points_world[lm]))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(cfg.iterations)
        keep = [True] * len(factors)
        result = values
        between = []
        if cfg.dense_weight > 0:
            in_problem = set(poses)
            for e in edges:
                if e.i in in_problem and e.j in in_problem:
                    info = _pose3_information(e.information) * cfg.dense_weight
                    noise = gtsam.noiseModel.Robust.Create(
                        huber, gtsam.noiseModel.Gaussian.Information(info)
                    )
                    between.append(
                        gtsam.BetweenFactorPose3(X(e.i), X(e.j), gtsam.Pose3(e.T_i_j), noise)
                    )
        for _ in range(2):  # solve, drop the outliers (as ORB-SLAM's local BA), solve again
            graph = gtsam.NonlinearFactorGraph()
            for a in anchors + between:
                graph.add(a)
            for (f, _bound), kept in zip(factors, keep, strict=True):
                if kept:
                    graph.add(f)
            result = gtsam.LevenbergMarquardtOptimizer(graph, result, params).optimize()
            keep = [float(np.sum(f.whitenedError(result) ** 2)) < bound for f, bound in factors]
        solved = {k: result.atPose3(X(k)).matrix() for k in poses}
        for k in moving:
            d = invert_pose(keyframes[k].T_world_cam) @ solved[k]
            if not np.all(np.isfinite(d)):
                return BundleResult([], len(used), len(obs), "diverged")
            move_m = float(np.linalg.norm(d[:3, 3]))
            move_deg = float(rotation_angle_deg(d[None, :3, :3])[0])
            if move_m > cfg.max_move_m or move_deg > cfg.max_move_deg:
                return BundleResult(
                    [],
                    len(used),
                    len(obs),
                    f"keyframe {k} moved {100 * move_m:.1f} cm, {move_deg:.1f} deg",
                )
        for lm in used:
            self.points_world[lm] = result.atPoint3(L(lm))
        for (k, i, _lm), kept in zip(obs, keep, strict=True):
            if not kept:  # an outlier observation leaves its landmark
                self.landmark_ids[k][i] = -1
        for k in moving:
            keyframes[k].T_world_cam = solved[k]
        if rewrite_edges:
            in_problem = set(poses)
            for e in edges:
                if (
                    e.i in in_problem
                    and e.j in in_problem
                    and (e.i in in_window or e.j in in_window)
                ):
                    e.T_i_j = invert_pose(solved[e.i]) @ solved[e.j]
        return BundleResult(list(moving), len(used), len(obs))
