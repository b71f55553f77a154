"""Sparse features for tracking: ORB keypoints on the static part of a frame, matched
against a keyframe's and solved by RANSAC PnP on the keyframe's depth.

Dense alignment (:mod:`nidtools.slam.odometry`) is precise but local: it converges
from a guess inside its basin and can settle on a wrong minimum when most of the view
is masked (a crowd) or the sensor's depth and colour disagree. Features matched by
appearance need no guess at all, so they give a second hypothesis that does not
depend on the motion model, and their inliers anchor the dense solution (they enter
its Gauss-Newton steps as reprojection residuals, :func:`anchor_points`).

Keypoints under the dynamic mask, dilated by ``mask_dilate_px`` (a mask's rim is where
a segmenter is least sure), are dropped before matching, and the masked pixels are
filled from the static ones around them before detection (:func:`_fill_masked`), so a
mover can never vote for a pose, nor shift a keypoint or its descriptor. Shapes:
keypoints (N, 2) pixel coordinates (u = column, v = row) of the full image; points
(N, 3) camera frame, metres, OpenCV axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import FeatureConfig
from nidtools.geometry import invert_pose, orthonormalize_pose


@dataclass
class FeatureView:
    """ORB features of one frame.

    Attributes:
        keypoints_px: (N, 2) float32 (u, v) of each keypoint, full-resolution pixels.
        descriptors: (N, 32) uint8 ORB descriptors.
        points_cam: (N, 3) float32 back-projected keypoints, camera frame; rows of
            keypoints without valid depth are 0 (see ``has_depth``).
        has_depth: (N,) bool.
    """

    keypoints_px: np.ndarray
    descriptors: np.ndarray
    points_cam: np.ndarray
    has_depth: np.ndarray

    def __len__(self) -> int:
        return len(self.keypoints_px)

    @classmethod
    def empty(cls) -> FeatureView:
        return cls(
            np.zeros((0, 2), np.float32),
            np.zeros((0, 32), np.uint8),
            np.zeros((0, 3), np.float32),
            np.zeros(0, bool),
        )


@dataclass
class PnPResult:
    """A pose from feature matches.

    Attributes:
        T_ref_cur: (4, 4) the current camera in the reference keyframe's frame.
        inliers: RANSAC inliers (matches consistent with the pose within
            ``reproj_px``).
        matches: matches tried (after the ratio test).
        cur_points: (inliers, 3) the inliers' current-frame points (camera frame), 0
            where the current frame has no depth there.
        cur_has_depth: (inliers,) bool.
        ref_px: (inliers, 2) where the reference keyframe saw them.
    """

    T_ref_cur: np.ndarray
    inliers: int
    matches: int
    cur_points: np.ndarray
    cur_has_depth: np.ndarray
    ref_px: np.ndarray


class FeatureExtractor:
    """ORB keypoints and descriptors, off the dilated dynamic mask, with depth."""

    def __init__(self, camera: PinholeCamera, cfg: FeatureConfig):
        self.camera = camera
        self.cfg = cfg
        self._orb = cv2.ORB_create(  # type: ignore[attr-defined]
            nfeatures=cfg.n_features, scaleFactor=1.2, nlevels=8, fastThreshold=cfg.fast_threshold
        )
        k = 2 * cfg.mask_dilate_px + 1
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))

    def extract(
        self, color_rgb: np.ndarray, depth_m: np.ndarray, dynamic: np.ndarray | None
    ) -> FeatureView:
        """Features of a frame.

        Args:
            color_rgb: (H, W, 3) uint8.
            depth_m: (H, W) float32 metres, 0 = invalid.
            dynamic: (H, W) bool pixels of movers, or None.
        """
        gray = cv2.cvtColor(color_rgb, cv2.COLOR_RGB2GRAY)
        allowed = None
        if dynamic is not None and dynamic.any():
            gray = _fill_masked(gray, dynamic)
            grown = cv2.dilate(dynamic.astype(np.uint8), self._kernel)
            allowed = np.where(grown > 0, 0, 255).astype(np.uint8)
        kps, desc = self._orb.detectAndCompute(gray, allowed)
        if desc is None or len(kps) == 0:
            return FeatureView.empty()
        uv = np.array([kp.pt for kp in kps], dtype=np.float32)
        H, W = depth_m.shape
        ui = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, W - 1)
        vi = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, H - 1)
        z = depth_m[vi, ui].astype(np.float32)
        has_depth = z > 0
        pts = self.camera.backproject(uv[:, 0], uv[:, 1], z).astype(np.float32)
        pts[~has_depth] = 0
        return FeatureView(uv, desc, pts, has_depth)


_FILL_BOX_PX = 31
"""Box of the normalised convolution that fills masked pixels (ORB's patch size)."""


def _fill_masked(gray: np.ndarray, dynamic: np.ndarray) -> np.ndarray:
    """``gray`` with its dynamic pixels replaced by a smooth continuation of the static
    pixels around them (normalised box convolution; the static mean where none is near).

    ORB's FAST test, its image pyramid and its descriptors read pixels up to a patch
    (31 px) away, so a keypoint off the dilated mask still saw the mover's pixels: a
    mover moved the pose of the ``hybrid`` front-end by 0.3 mm in
    ``tests/slam/test_masked_tracking.py``. Filled, nothing under the mask reaches a
    keypoint, and the fill is smooth so that it makes no corners of its own."""
    static = (~dynamic).astype(np.float32)
    values = gray.astype(np.float32) * static
    box = (_FILL_BOX_PX, _FILL_BOX_PX)
    num = cv2.boxFilter(values, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    den = cv2.boxFilter(static, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    mean = float(values.sum() / max(static.sum(), 1.0))
    fill = np.where(den > 0.5, num / np.maximum(den, 1e-6), mean)
    out = gray.copy()
    out[dynamic] = np.clip(np.rint(fill[dynamic]), 0, 255).astype(np.uint8)
    return out


def match(ref: FeatureView, cur: FeatureView, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_ref, i_cur)`` of mutual nearest neighbours (Hamming distance) that
    also pass Lowe's ratio test in the current-to-reference direction."""
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if len(ref) < 2 or len(cur) < 2:
        return none
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = bf.knnMatch(cur.descriptors, ref.descriptors, k=2)
    best = np.array(
        [(m[0].queryIdx, m[0].trainIdx, m[0].distance, m[1].distance) for m in knn if len(m) == 2],
        dtype=np.float64,
    )
    if len(best) == 0:
        return none
    keep = best[:, 2] < ratio * best[:, 3]
    i_cur, i_ref = best[keep, 0].astype(np.int64), best[keep, 1].astype(np.int64)
    # Mutual: the reference feature's own nearest current feature is this one.
    back = bf.match(ref.descriptors[i_ref], cur.descriptors)
    mutual = np.array([b.trainIdx for b in back], dtype=np.int64) == i_cur
    return i_ref[mutual], i_cur[mutual]


def solve_pnp(
    ref: FeatureView, cur: FeatureView, camera: PinholeCamera, cfg: FeatureConfig
) -> PnPResult | None:
    """``T_ref_cur`` from the matches whose reference keypoint has depth (RANSAC PnP,
    refined on the inliers by Levenberg-Marquardt); None with fewer than
    ``cfg.min_inliers`` inliers."""
    i_ref, i_cur = match(ref, cur, cfg.ratio)
    use = ref.has_depth[i_ref]
    i_ref, i_cur = i_ref[use], i_cur[use]
    if len(i_ref) < max(cfg.min_inliers, 6):
        return None
    obj = ref.points_cam[i_ref].astype(np.float64)
    img = cur.keypoints_px[i_cur].astype(np.float64)
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        obj,
        img,
        camera.K,
        None,
        iterationsCount=cfg.ransac_iterations,
        reprojectionError=cfg.reproj_px,
        confidence=0.999,
        flags=cv2.SOLVEPNP_EPNP,
    )
    if not ok or inl is None or len(inl) < cfg.min_inliers:
        return None
    inl = inl[:, 0]
    rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], camera.K, None, rvec, tvec)
    T_cur_ref = np.eye(4)
    T_cur_ref[:3, :3] = cv2.Rodrigues(rvec)[0]
    T_cur_ref[:3, 3] = tvec[:, 0]
    if not np.all(np.isfinite(T_cur_ref)):
        return None
    T_ref_cur = orthonormalize_pose(invert_pose(T_cur_ref))
    # Re-check every tried match at the refined pose: the inliers the anchors use.
    q = obj @ T_cur_ref[:3, :3].T + T_cur_ref[:3, 3]
    u, v, front = camera.project(q)
    err = np.hypot(u - img[:, 0], v - img[:, 1])
    final = front & (err < cfg.reproj_px)
    if final.sum() < cfg.min_inliers:
        return None
    c = i_cur[final]
    return PnPResult(
        T_ref_cur,
        int(final.sum()),
        len(i_ref),
        cur.points_cam[c],
        cur.has_depth[c],
        ref.keypoints_px[i_ref[final]],
    )


def anchor_points(pnp: PnPResult) -> tuple[np.ndarray, np.ndarray]:
    """The PnP inliers that the current frame measured, as ``(points_cur (M, 3),
    ref_px (M, 2))``: the reprojection residuals dense alignment adds
    (:func:`nidtools.slam.odometry.align`'s ``anchors``)."""
    return pnp.cur_points[pnp.cur_has_depth], pnp.ref_px[pnp.cur_has_depth]
