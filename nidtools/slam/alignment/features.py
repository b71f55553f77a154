"""Sparse features for tracking: ORB keypoints on the static part of a frame, matched
against a keyframe's and solved by RANSAC PnP on the keyframe's depth.

Dense alignment (:mod:`nidtools.slam.alignment.odometry`) is precise but local: it converges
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

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import cv2
import numpy as np
from numba import types
from numba.extending import intrinsic

from nidtools.camera import PinholeCamera
from nidtools.config import FeatureConfig
from nidtools.geometry import invert_pose, orthonormalize_pose
from nidtools.jit import njit
from nidtools.slam.alignment.pyramid import halve_mask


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
            nfeatures=cfg.n_features,
            scaleFactor=1.2,
            nlevels=cfg.n_levels,
            fastThreshold=cfg.fast_threshold,
        )
        self._factor = 2**cfg.first_level
        k = 2 * -(-cfg.mask_dilate_px // self._factor) + 1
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
        for _ in range(self.cfg.first_level):  # as the dense pyramid halves
            h, w = gray.shape[0] // 2, gray.shape[1] // 2
            gray = cv2.resize(gray[: 2 * h, : 2 * w], (w, h), interpolation=cv2.INTER_AREA)
            if dynamic is not None:
                dynamic = halve_mask(dynamic)
        allowed = None
        if dynamic is not None and dynamic.any():
            gray = _fill_masked(gray, dynamic)
            grown = cv2.dilate(dynamic.astype(np.uint8), self._kernel)
            allowed = np.where(grown > 0, 0, 255).astype(np.uint8)
        kps, desc = self._orb.detectAndCompute(gray, allowed)
        if desc is None or len(kps) == 0:
            return FeatureView.empty()
        uv = np.asarray(cv2.KeyPoint.convert(kps), dtype=np.float32).reshape(-1, 2)
        if self._factor > 1:  # pixel centres: u = f (u' + 0.5) - 0.5
            uv = self._factor * (uv + 0.5) - 0.5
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
    ``tests/slam/tracking/test_masked_tracking.py``. Filled, nothing under the mask reaches a
    keypoint, and the fill is smooth so that it makes no corners of its own."""
    # Exact integer sums (at most 255 * 31 * 31 < 2**24, so float32 holds them) from
    # uint8 inputs, and the fill written with a full-image pass under the mask: the same
    # image as float32 box sums read out at the masked pixels, in 1.1-1.6 ms against
    # 1.7-3.6 ms on the pasted crowds (frames half masked).
    static = np.logical_not(dynamic).view(np.uint8)
    values = gray * static
    box = (_FILL_BOX_PX, _FILL_BOX_PX)
    num = cv2.boxFilter(values, cv2.CV_32F, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    den = cv2.boxFilter(static, cv2.CV_32F, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    mean = cv2.sumElems(values)[0] / max(cv2.countNonZero(static), 1)
    fill = num / np.maximum(den, np.float32(1e-6))
    fill[den <= 0.5] = mean
    out = gray.copy()
    np.copyto(out, np.clip(np.rint(fill), 0, 255).astype(np.uint8), where=dynamic)
    return out


def match(ref: FeatureView, cur: FeatureView, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_ref, i_cur)`` of mutual nearest neighbours (Hamming distance) that
    also pass Lowe's ratio test in the current-to-reference direction.

    Brute force, as OpenCV's ``BFMatcher(NORM_HAMMING)`` does it and with its ties (the
    lower index first; the same matches, tested), in one compiled pass over 64-bit
    words with the CPU's popcount that finds the reverse match too: 1000 x 1000 ORB
    descriptors of fr1/rpy take it 1.7 ms (1.9 with a second pass for the reverse
    match), against 8.3 ms with the matcher's ``knnMatch`` and ``match`` (6.8 ms for its
    distances alone, ``cv2.batchDistance``)."""
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if len(ref) < 2 or len(cur) < 2:
        return none
    ref_words, cur_words = _words(ref.descriptors), _words(cur.descriptors)
    dist, nearest, back = _nearest_two(cur_words, ref_words)
    keep = dist[:, 0] < ratio * dist[:, 1].astype(np.float64)
    i_cur = np.flatnonzero(keep)
    i_ref = nearest[keep, 0]
    # Mutual: the reference feature's own nearest current feature is this one.
    mutual = back[i_ref] == i_cur
    return i_ref[mutual], i_cur[mutual]


def _words(descriptors: np.ndarray) -> np.ndarray:
    """(N, 32) uint8 ORB descriptors as (N, 4) uint64 words."""
    if descriptors.ndim != 2 or descriptors.shape[1] != 32 or descriptors.dtype != np.uint8:
        raise ValueError(f"ORB descriptors are (N, 32) uint8, not {descriptors.shape}")
    return np.ascontiguousarray(descriptors).view(np.uint64)


def _ctpop(typingctx, x):
    """Set bits of a uint64 (LLVM's ctpop: the CPU's popcount instruction)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return sig, codegen


_popcount = cast(Callable[[Any], Any], intrinsic(_ctpop))
"""``_ctpop`` callable from compiled code (uint64 -> uint64)."""


@njit
def _nearest_two(query: np.ndarray, train: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per query row (Q, 4) uint64 (a 256-bit ORB descriptor), the two train rows
    (T >= 2, 4) of least Hamming distance: (Q, 2) int64 distances and (Q, 2) int64
    indices, nearest first, a tie keeping the lower index first (as OpenCV's
    ``batchDistance``); and per train row the nearest query row, (T,) int64, ties the
    same way (the reverse match, from the same distances: one pass, not two)."""
    n_q, n_t = query.shape[0], train.shape[0]
    dist = np.empty((n_q, 2), dtype=np.int64)
    idx = np.empty((n_q, 2), dtype=np.int64)
    back_dist = np.full(n_t, np.int64(1) << 62, dtype=np.int64)
    back = np.full(n_t, -1, dtype=np.int64)
    for q in range(n_q):
        q0, q1, q2, q3 = query[q, 0], query[q, 1], query[q, 2], query[q, 3]
        best0 = best1 = np.int64(1) << 62
        i0 = i1 = -1
        for t in range(n_t):
            d = np.int64(
                _popcount(q0 ^ train[t, 0])
                + _popcount(q1 ^ train[t, 1])
                + _popcount(q2 ^ train[t, 2])
                + _popcount(q3 ^ train[t, 3])
            )
            if d < back_dist[t]:
                back_dist[t], back[t] = d, q
            if d < best1:
                if d < best0:
                    best1, i1 = best0, i0
                    best0, i0 = d, t
                else:
                    best1, i1 = d, t
        dist[q, 0], dist[q, 1] = best0, best1
        idx[q, 0], idx[q, 1] = i0, i1
    return dist, idx, back


@dataclass
class RansacPnP:
    """RANSAC PnP of a current frame against a reference (:func:`ransac_pnp`).

    Attributes:
        i_ref, i_cur: (M,) the matches tried: feature indices in the reference (each with
            depth) and in the current frame.
        points_ref: (M, 3) float64 the reference's back-projected keypoints, camera frame.
        px_cur: (M, 2) float64 the current frame's keypoints, pixels.
        rvec, tvec: (3, 1) RANSAC's ``T_cur_ref`` (EPnP, not refined), OpenCV's form.
        inliers: (K,) indices into the matches of RANSAC's inliers.
    """

    i_ref: np.ndarray
    i_cur: np.ndarray
    points_ref: np.ndarray
    px_cur: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    inliers: np.ndarray


def pose_from_rvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """(4, 4) the pose OpenCV's ``rvec`` (Rodrigues) and ``tvec`` describe."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec[:, 0]
    return T


def ransac_pnp(
    ref: FeatureView, cur: FeatureView, camera: PinholeCamera, cfg: FeatureConfig
) -> RansacPnP | None:
    """Match ``cur`` to ``ref`` (:func:`match`), keep the matches whose reference
    keypoint has depth, and solve RANSAC PnP (EPnP) on them; None with fewer than
    ``cfg.min_inliers`` matches or inliers."""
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
    return RansacPnP(i_ref, i_cur, obj, img, rvec, tvec, inl[:, 0])


def solve_pnp(
    ref: FeatureView, cur: FeatureView, camera: PinholeCamera, cfg: FeatureConfig
) -> PnPResult | None:
    """``T_ref_cur`` from the matches whose reference keypoint has depth (RANSAC PnP,
    refined on the inliers by Levenberg-Marquardt); None with fewer than
    ``cfg.min_inliers`` inliers."""
    r = ransac_pnp(ref, cur, camera, cfg)
    if r is None:
        return None
    i_ref, i_cur, obj, img, inl = r.i_ref, r.i_cur, r.points_ref, r.px_cur, r.inliers
    rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], camera.K, None, r.rvec, r.tvec)
    T_cur_ref = pose_from_rvec(rvec, tvec)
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
    (:func:`nidtools.slam.alignment.odometry.align`'s ``anchors``)."""
    return pnp.cur_points[pnp.cur_has_depth], pnp.ref_px[pnp.cur_has_depth]
