"""Geometric motion masks: pixels that stand in front of the static scene the keyframes saw.

A segmentation network finds the movers it knows, in the frames where it finds them; it
misses people it does not detect (occluded, small, cut by the border) and every mover
outside its classes (a pushed box, a chair, a door). The geometric check, after
DynaSLAM's multi-view test and the residual segmentation of StaticFusion/ReFusion:

1. The static depth of the last keyframes (their dynamic pixels already removed) is
   forward-warped into the tracked frame, keeping the nearest surface per pixel (a
   z-buffer), at half resolution.
2. A pixel is *in front* when its measured depth is nearer than the predicted one by
   more than the sensor's noise allows: ``k * sqrt(2) * sigma(z)`` with the Kinect model
   ``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` m (Nguyen et al. 2012), and at least
   ``min_margin_m``. Only points in front count: background that a mover uncovered
   (it walked away) lies *behind* the keyframe's surface and is never flagged, and
   where no keyframe saw anything there is no prediction and no flag. Nor is a pixel
   whose point lands outside every keyframe's image: it stands in front of what a
   keyframe saw only through parallax (near geometry coming in at the image border),
   where that keyframe never looked (``slam.motion.seeds_in_view``).
   In fast rotation the rigid warp itself is off by several pixels (Kinect's rolling
   shutters, the depth/colour/pose timing): on fr1/rpy, with ground-truth poses, 17-30%
   of a frame then seems to stand in front of a keyframe 25-30 degrees away. So the
   prediction a pixel is compared with is the nearest within the image motion of that
   fast a turn (:func:`warp_slack_px`), and in slow motion the one at the pixel.
3. Slivers of pose error at depth edges are removed by a morphological opening and a
   minimum region size (connected components); what is left grows, a few pixels at a
   time, over neighbours of continuous depth up to the depth edges around it, so the
   whole mover is masked, not only the part that moved off the background.

The result joins the segmenter's mask; the frame is then tracked again without it (see
:meth:`nidtools.slam.system.SlamSystem.process`).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from nidtools.camera import DEPTH_NOISE_MODEL, PinholeCamera
from nidtools.config import MotionConfig
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.jit import njit

_KERNEL = np.ones((3, 3), np.uint8)


def predict_depth(
    views: list[tuple[np.ndarray, np.ndarray]], T_world_cam: np.ndarray, camera: PinholeCamera
) -> np.ndarray:
    """(h, w) float32 depth of the nearest static surface the ``views`` saw, seen from
    ``T_world_cam`` by ``camera``; 0 where none. ``views``: (depth (h, w), T_world_view)
    pairs at ``camera``'s resolution, dynamic pixels 0."""
    pred = _predict(views, T_world_cam, camera)
    pred[np.isinf(pred)] = 0
    return pred


def _predict(
    views: list[tuple[np.ndarray, np.ndarray]], T_world_cam: np.ndarray, camera: PinholeCamera
) -> np.ndarray:
    """:func:`predict_depth` with inf, not 0, where there is none."""
    h, w = camera.height, camera.width
    pred = np.full((h, w), np.inf, dtype=np.float32)
    T_cam_world = invert_pose(T_world_cam)
    intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy)
    for depth, T_world_view in views:
        _splat_nearest(pred, depth, T_cam_world @ T_world_view, intrinsics)
    # Forward warping leaves one-pixel holes where the view magnifies (the camera moved
    # closer); each takes the nearest surface around it (a 3x3 min filter), which can
    # only lower the prediction, so it never adds a flag.
    return _fill_holes(pred, cv2.erode(pred, _KERNEL, borderType=cv2.BORDER_REPLICATE))


@njit
def _fill_holes(pred: np.ndarray, eroded: np.ndarray) -> np.ndarray:
    """The z-buffer ``pred`` (h, w, float32, inf where nothing landed) with its holes
    taken from ``eroded`` (its 3x3 min), in place; inf where still none."""
    h, w = pred.shape
    for v in range(h):
        for u in range(w):
            if not pred[v, u] < np.inf:  # a hole (inf; nan never lands)
                pred[v, u] = eroded[v, u]
    return pred


@njit
def _splat_nearest(
    pred: np.ndarray,
    depth: np.ndarray,
    T_cam_view: np.ndarray,
    intrinsics: tuple[float, float, float, float],
) -> None:
    """Forward-warp a view's (h, w) depth into ``pred`` (h, w, float32, inf where
    nothing landed yet), keeping the nearest surface per pixel (a z-buffer): each
    valid pixel is back-projected, moved by ``T_cam_view`` (4, 4) and rounded to the
    nearest pixel of the same camera (``intrinsics``: fx, fy, cx, cy)."""
    fx, fy, cx, cy = intrinsics
    h, w = pred.shape
    rows, cols = depth.shape
    # The rays' (u - cx) / fx and (v - cy) / fy once per column and row (the same
    # float64 values as per pixel), the transform's entries out of the loop.
    ray_x = np.empty(cols)
    for u in range(cols):
        ray_x[u] = (u - cx) / fx
    ray_y = np.empty(rows)
    for v in range(rows):
        ray_y[v] = (v - cy) / fy
    T = T_cam_view
    t00, t01, t02, t03 = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    t10, t11, t12, t13 = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    t20, t21, t22, t23 = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    for v in range(rows):
        ry = ray_y[v]
        for u in range(cols):
            z = np.float64(depth[v, u])
            if z <= 0:
                continue
            x, y = ray_x[u] * z, ry * z
            qz = t20 * x + t21 * y + t22 * z + t23
            if qz <= 1e-3:
                continue
            qx = t00 * x + t01 * y + t02 * z + t03
            qy = t10 * x + t11 * y + t12 * z + t13
            uc = np.rint(fx * qx / qz + cx)
            vc = np.rint(fy * qy / qz + cy)
            if 0 <= uc < w and 0 <= vc < h:
                ui, vi = int(uc), int(vc)
                zc = np.float32(qz)
                if zc < pred[vi, ui]:
                    pred[vi, ui] = zc


def motion_mask(
    depth_m: np.ndarray,
    T_world_cam: np.ndarray,
    views: list[tuple[np.ndarray, np.ndarray]],
    camera: PinholeCamera,
    cfg: MotionConfig,
    slack_px: float = 0.0,
) -> np.ndarray:
    """(H, W) bool: pixels of ``depth_m`` in front of the static surface ``views`` saw.

    Args:
        depth_m: (H, W) the frame's measured depth (all pixels), metres, 0 invalid.
        T_world_cam: the frame's tracked pose.
        views: (static depth (H, W), T_world_view) of keyframes, dynamic pixels 0.
        camera: the frame's camera (H, W).
        cfg: thresholds (``slam.motion``).
        slack_px: how far (pixels of ``camera``) the warp may be off (see
            :func:`warp_slack_px`); a seed must be in front of every prediction this near.
    """
    H, W = depth_m.shape
    s = max(int(cfg.stride), 1)
    small = _subsampled(camera, s)
    d = depth_m[::s, ::s]
    pred = _predict([(vd[::s, ::s], T) for vd, T in views], T_world_cam, small)
    # In fast rotation a rigid warp is off by several pixels (the sensors' rolling
    # shutters and the depth/colour/pose timing), and every depth edge then seems to
    # slide over its neighbours. Seeds must stand in front of the nearest prediction
    # within that distance, not only of the one at their pixel; the opening below
    # already removes one-pixel slivers, so the first pixel of slack needs no window.
    r = max(int(slack_px / s) - 1, 0)
    if r > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * r + 1, 2 * r + 1))
        near = cv2.erode(pred, kernel, borderType=cv2.BORDER_REPLICATE)
    else:
        near = pred
    front, weak = _in_front(
        d,
        pred,
        near,
        float(cfg.sigmas) * np.sqrt(2.0),
        cfg.min_margin_m,
        cfg.weak_ratio,
        cfg.margin_ratio,
    )
    front = cv2.morphologyEx(front, cv2.MORPH_OPEN, _KERNEL)
    if cfg.seeds_in_view and front.any():
        # Only seeds some keyframe looked at: see MotionConfig.seeds_in_view.
        T_view_cams = np.stack([invert_pose(T) @ T_world_cam for _, T in views])
        _drop_unseen(front, d, T_view_cams, (small.fx, small.fy, small.cx, small.cy))
    if not front.any():
        mask = np.zeros(d.shape, dtype=bool)
    else:
        # (BBDT: the same components as the default algorithm, which with the stats took
        # 0.87 against 0.60 ms on 320x240 crowd masks)
        n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
            front, 8, cv2.CV_32S, cv2.CCL_BBDT
        )
        min_px = cfg.min_region_share * d.size
        keep = np.zeros(n, dtype=bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
        mask = keep[np.asarray(labels)]
    if mask.any():
        # Hysteresis: seeds grow only over pixels that are also in front (of the same
        # nearest prediction), by a smaller margin, or that no keyframe predicts; a static
        # surface around a false seed matches its prediction, so it cannot spread over it.
        mask = _grow_to_depth_edges(mask, d, weak, cfg.grow_steps, cfg.edge_ratio)
    if s == 1:
        return mask
    out = np.zeros((H, W), dtype=bool)
    for a in range(s):  # each small pixel covers s x s pixels (the last ones cut)
        for b in range(s):
            rows, cols = out[a::s, b::s].shape
            out[a::s, b::s] = mask[:rows, :cols]
    return out


@njit
def _in_front(
    d: np.ndarray,
    pred: np.ndarray,
    near: np.ndarray,
    k: float,
    min_margin_m: float,
    weak_ratio: float,
    margin_ratio: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The seeds and the pixels they may grow over (see :func:`motion_mask`).

    ``d``: (h, w) measured depth; ``pred``: the prediction at each pixel (inf: none);
    ``near``: the nearest prediction within the warp's slack (inf: none); ``k`` the
    noise multiple. A pixel is a seed (uint8 1) when nearer than ``near`` by
    ``tau = max(k sigma(near), min_margin_m, margin_ratio near)``, and may be grown over (bool) when
    nearer by ``weak_ratio * tau`` or unpredicted. The arithmetic is numpy's on these
    dtypes: sigma in float32, tau and the comparisons in float64.
    """
    h, w = d.shape
    front = np.zeros((h, w), np.uint8)
    weak = np.zeros((h, w), np.bool_)
    # depth_sigma_m's model, on float32 as numpy computes it for a float32 array
    a = np.float32(DEPTH_NOISE_MODEL[0])
    b = np.float32(DEPTH_NOISE_MODEL[1])
    c = np.float32(DEPTH_NOISE_MODEL[2])
    for v in range(h):
        for u in range(w):
            dv = d[v, u]
            if not dv > 0:
                continue
            if not pred[v, u] < np.inf:
                weak[v, u] = True  # no keyframe predicts it
                continue
            z = near[v, u]
            e = z - c
            sigma = a + b * (e * e)
            tau = max(k * np.float64(sigma), min_margin_m, margin_ratio * np.float64(z))
            front[v, u] = np.float64(dv) < np.float64(z) - tau
            weak[v, u] = np.float64(dv) < np.float64(z) - weak_ratio * tau
    return front, weak


@njit
def _drop_unseen(
    front: np.ndarray,
    d: np.ndarray,
    T_view_cams: np.ndarray,
    intrinsics: tuple[float, float, float, float],
) -> None:
    """Clear, in place, the seeds (``front``: (h, w) uint8, 1 = seed) whose point no
    view looked at: back-projected at its depth ``d`` (h, w, metres) and moved into each
    view by ``T_view_cams`` (n, 4, 4), it lies behind every view's camera or outside
    every view's image (rounded to the nearest pixel as :func:`_splat_nearest` rounds).
    Views and frame share the camera (``intrinsics``: fx, fy, cx, cy; size (h, w)).

    Such a pixel stands in front of a surface a view saw only through parallax: that
    view never looked along this pixel's ray where the point is, so the point may be
    static geometry it simply did not see (near objects coming in at the image border
    as the camera moves), not a mover (see :class:`~nidtools.config.MotionConfig`)."""
    fx, fy, cx, cy = intrinsics
    h, w = front.shape
    for v in range(h):
        for u in range(w):
            if front[v, u] == 0:
                continue
            z = np.float64(d[v, u])
            x, y = (u - cx) / fx * z, (v - cy) / fy * z
            seen = False
            for i in range(T_view_cams.shape[0]):
                T = T_view_cams[i]
                qz = T[2, 0] * x + T[2, 1] * y + T[2, 2] * z + T[2, 3]
                if qz <= 1e-3:
                    continue
                qx = T[0, 0] * x + T[0, 1] * y + T[0, 2] * z + T[0, 3]
                qy = T[1, 0] * x + T[1, 1] * y + T[1, 2] * z + T[1, 3]
                uc = np.rint(fx * qx / qz + cx)
                vc = np.rint(fy * qy / qz + cy)
                if 0 <= uc < w and 0 <= vc < h:
                    seen = True
                    break
            if not seen:
                front[v, u] = 0


def warp_slack_px(T_prev_cur: np.ndarray, camera: PinholeCamera, cfg: MotionConfig) -> float:
    """Pixels by which a warp into a frame may be off: the image motion of the frame's
    rotation ``T_prev_cur`` (since the previous frame) over ``cfg.slide_frames`` of a
    frame. On fr1/rpy (60-120 deg/s) that is 8-16 px at 640x480; in slow hand-held
    motion (15 deg/s) about 1 px, where the test stays per pixel."""
    angle_rad = float(np.radians(rotation_angle_deg(T_prev_cur[None, :3, :3])[0]))
    return angle_rad * cfg.slide_frames * camera.fx


def _subsampled(camera: PinholeCamera, s: int) -> PinholeCamera:
    """The camera of ``image[::s, ::s]``: pixel (u, v) there is (s u, s v) here."""
    if s == 1:
        return camera
    return replace(
        camera,
        width=-(-camera.width // s),
        height=-(-camera.height // s),
        fx=camera.fx / s,
        fy=camera.fy / s,
        cx=camera.cx / s,
        cy=camera.cy / s,
    )


def load_compiled(depth_m: np.ndarray, cfg: MotionConfig) -> None:
    """Run :func:`motion_mask`'s compiled loops that only a seed reaches (the seed check
    against the views' images and the region growing) once on a one-pixel seed of
    ``depth_m`` (H, W), results dropped: their first call in a process loads their
    machine code (16 ms for the growing), which would otherwise fall on the first frame
    where a mover is seen."""
    s = max(int(cfg.stride), 1)
    d = depth_m[::s, ::s]
    seed = np.zeros(d.shape, dtype=bool)
    seed[0, 0] = True
    _drop_unseen(seed.view(np.uint8).copy(), d, np.eye(4)[None], (1.0, 1.0, 0.0, 0.0))
    _grow_to_depth_edges(seed, d, np.zeros(d.shape, dtype=bool), 1, cfg.edge_ratio)


def _grow_to_depth_edges(
    mask: np.ndarray, depth: np.ndarray, allowed: np.ndarray, steps: int, edge_ratio: float
) -> np.ndarray:
    """Grow ``mask`` by up to ``steps`` pixels over ``allowed`` neighbours whose depth
    continues the masked neighbour's (within ``edge_ratio`` of it); invalid depth next
    to the region (the sensor's holes at a mover's silhouette) joins it too."""
    # Growth reaches at most ``steps`` pixels past the mask: work on that box only (the
    # same result, a fraction of the pixels when the movers are small).
    v = np.flatnonzero(mask.any(axis=1))
    if v.size == 0:
        return mask
    u = np.flatnonzero(mask.any(axis=0))
    H, W = mask.shape
    v0, v1 = max(int(v[0]) - steps - 1, 0), min(int(v[-1]) + steps + 2, H)
    u0, u1 = max(int(u[0]) - steps - 1, 0), min(int(u[-1]) + steps + 2, W)
    box = (slice(v0, v1), slice(u0, u1))
    out = mask.copy()
    # Contiguous boxes, as a whole-image box is: one compiled specialisation for both
    # (:func:`load_compiled` loads it; a second one loaded on the first crowd frame).
    seed = np.ascontiguousarray(mask[box])
    # Only the seed's rim (pixels with a neighbour outside it) borders pixels that can
    # join: the first step starts from it, not from every seed pixel (half the view in
    # a crowd).
    rim = seed & (cv2.erode(seed.view(np.uint8), _KERNEL) == 0)
    out[box] = _grow(seed, rim, depth[box], np.ascontiguousarray(allowed[box]), steps, edge_ratio)
    return out


@njit
def _grow(
    mask: np.ndarray,
    rim: np.ndarray,
    depth: np.ndarray,
    allowed: np.ndarray,
    steps: int,
    edge_ratio: float,
) -> np.ndarray:
    """``mask`` grown ``steps`` times by one pixel (8-neighbours), each time over the
    ring pixels whose depth is invalid, or ``allowed`` and within ``edge_ratio`` of the
    farthest masked neighbour's depth. ``rim``: the mask's pixels with a neighbour
    outside it (the only ones a pixel outside can neighbour). Only the neighbours of the
    last step's pixels can join at the next (the others' masked neighbours did not
    change), so each step visits the new front, not the whole image; each pixel's
    farthest masked neighbour is kept up to date as its neighbours join (the same
    maximum as reading its 3 x 3 window at every visit, 2.6x faster on the crowds)."""
    H, W = mask.shape
    grown = mask.copy()
    near = np.zeros((H, W), np.float32)  # farthest depth of the neighbours joined so far
    front_v = np.empty(H * W, np.int32)
    front_u = np.empty(H * W, np.int32)
    n_front = 0
    for v in range(H):
        for u in range(W):
            if rim[v, u]:
                front_v[n_front], front_u[n_front] = v, u
                n_front += 1
    seen = np.zeros((H, W), np.int32)  # the last step a pixel was considered at
    new_v = np.empty(H * W, np.int32)
    new_u = np.empty(H * W, np.int32)
    for step in range(1, steps + 1):
        # The last step's pixels (the rim at the first) join their neighbours' maxima
        # only now: a step reads the mask as it was before it.
        for f in range(n_front):
            fv, fu = front_v[f], front_u[f]
            dz = depth[fv, fu]
            for a in range(max(fv - 1, 0), min(fv + 2, H)):
                for b in range(max(fu - 1, 0), min(fu + 2, W)):
                    if dz > near[a, b]:
                        near[a, b] = dz
        n_new = 0
        for f in range(n_front):
            for dv in range(-1, 2):
                for du in range(-1, 2):
                    a, b = front_v[f] + dv, front_u[f] + du
                    if a < 0 or a >= H or b < 0 or b >= W or grown[a, b]:
                        continue
                    if seen[a, b] == step:
                        continue
                    seen[a, b] = step
                    nz = near[a, b]
                    if nz <= 0:
                        continue
                    d = depth[a, b]
                    if d <= 0 or (allowed[a, b] and abs(d - nz) <= edge_ratio * nz):
                        new_v[n_new], new_u[n_new] = a, b
                        n_new += 1
        if n_new == 0:
            break
        for k in range(n_new):
            grown[new_v[k], new_u[k]] = True
        front_v[:n_new], front_u[:n_new] = new_v[:n_new], new_u[:n_new]
        n_front = n_new
    return grown
