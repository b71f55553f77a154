"""Dense RGB-D alignment: coarse-to-fine Gauss-Newton on geometric and photometric error.

Aligns a *current* frame to a *reference* view (a keyframe, or depth rendered from
the map), estimating ``T_ref_cur``. Per pyramid level, each valid current pixel is
back-projected, moved by the estimate and projected into the reference
(projective data association, as KinectFusion); it contributes

* a point-to-plane residual ``n_ref . (q - v_ref)`` (metres), and
* a photometric residual ``I_ref(pi(q)) - I_cur`` (intensity in [0, 1]),

each with a Huber weight, normalised by ``sigma_geo_m`` and ``sigma_photo``. The
update is a left perturbation ``T <- exp(xi) T`` with ``xi = (rho, phi)``. Coarse
levels catch large rotations (fr1/rpy turns up to 190 deg/s), fine levels refine.

Shapes: images are (H, W); points (N, 3) in metres, camera frames OpenCV-style.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import TrackingConfig
from nidtools.geometry import orthonormalize_pose, se3_exp


@dataclass
class Level:
    """One pyramid level of an RGB-D view.

    Attributes:
        depth_m: (H, W) float32, 0 = invalid or excluded (e.g. dynamic pixels).
        gray: (H, W) float32 intensity in [0, 1].
        grad_x, grad_y: (H, W) float32 intensity gradients per pixel.
        vertex: (H, W, 3) float32 back-projected points, camera frame.
        normal: (H, W, 3) float32 unit normals facing the camera (0 where unknown).
        fx, fy, cx, cy: intrinsics of this level.
        dynamic: (H, W) bool pixels of moving objects (their depth is already 0; this
            also keeps them out of the photometric term), or None.
    """

    depth_m: np.ndarray
    gray: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    vertex: np.ndarray
    normal: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    dynamic: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth_m.shape


def _vertex_map(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    H, W = depth.shape
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    x = (u - cx) / fx * depth
    y = (v - cy) / fy * depth
    return np.stack([x, y, depth], axis=-1).astype(np.float32)


def _normal_map(vertex: np.ndarray, depth: np.ndarray, max_jump_m: float = 0.1) -> np.ndarray:
    """Normals from central differences of the vertex map; 0 where neighbours are
    missing or across depth jumps."""
    n = np.zeros_like(vertex)
    dx = vertex[1:-1, 2:] - vertex[1:-1, :-2]
    dy = vertex[2:, 1:-1] - vertex[:-2, 1:-1]
    c = np.cross(dx, dy)
    norm = np.linalg.norm(c, axis=-1, keepdims=True)
    d = depth
    ok = (
        (d[1:-1, 2:] > 0)
        & (d[1:-1, :-2] > 0)
        & (d[2:, 1:-1] > 0)
        & (d[:-2, 1:-1] > 0)
        & (d[1:-1, 1:-1] > 0)
        & (np.abs(d[1:-1, 2:] - d[1:-1, :-2]) < max_jump_m)
        & (np.abs(d[2:, 1:-1] - d[:-2, 1:-1]) < max_jump_m)
        & (norm[..., 0] > 1e-12)
    )
    c = np.where(ok[..., None], c / np.maximum(norm, 1e-12), 0)
    # Face the camera: normals point against the viewing ray (n . v < 0).
    flip = np.sum(c * vertex[1:-1, 1:-1], axis=-1, keepdims=True) > 0
    n[1:-1, 1:-1] = np.where(flip, -c, c)
    return n


def _downsample_depth(depth: np.ndarray) -> np.ndarray:
    """Halve a depth image: mean of the valid values of each 2x2 block, if they agree
    within 5 cm (else the nearest), so no value is invented across an edge."""
    H, W = depth.shape
    blocks = depth[: H // 2 * 2, : W // 2 * 2].reshape(H // 2, 2, W // 2, 2)
    d = blocks.transpose(0, 2, 1, 3).reshape(H // 2, W // 2, 4)
    valid = d > 0
    n = valid.sum(-1)
    mean = np.where(n > 0, d.sum(-1) / np.maximum(n, 1), 0)
    big = np.where(valid, d, -np.inf).max(-1)
    small = np.where(valid, d, np.inf).min(-1)
    agree = (big - small) < 0.05
    return np.where(n > 0, np.where(agree, mean, small), 0).astype(np.float32)


def make_level(
    depth_m: np.ndarray, gray: np.ndarray, fx: float, fy: float, cx: float, cy: float
) -> Level:
    """A pyramid level from depth (0 = invalid) and gray intensity at the same size."""
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
    vertex = _vertex_map(depth_m, fx, fy, cx, cy)
    return Level(depth_m, gray, gx, gy, vertex, _normal_map(vertex, depth_m), fx, fy, cx, cy)


def build_pyramid(
    color_rgb: np.ndarray,
    depth_m: np.ndarray,
    camera: PinholeCamera,
    levels: int,
    first_level: int = 1,
    dynamic: np.ndarray | None = None,
) -> list[Level]:
    """Pyramid, finest first, starting at ``first_level`` halvings of the full image.

    Args:
        color_rgb: (H, W, 3) uint8. depth_m: (H, W) float32 metres, 0 = invalid (set
            excluded pixels, e.g. dynamic ones, to 0 before).
        levels: number of levels returned.
        dynamic: (H, W) bool mask of moving objects, or None.
    """
    gray: np.ndarray = cv2.cvtColor(color_rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    depth: np.ndarray = depth_m.astype(np.float32)
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    dyn: np.ndarray | None = (
        None if dynamic is None or not dynamic.any() else dynamic.astype(np.uint8)
    )
    out = []
    for k in range(first_level + levels):
        if k >= first_level:
            level = make_level(depth, gray, fx, fy, cx, cy)
            level.dynamic = None if dyn is None else dyn.astype(bool)
            out.append(level)
        if k == first_level + levels - 1:
            break
        depth = _downsample_depth(depth)
        if dyn is not None:  # a coarse pixel is dynamic if any of its four is
            h2, w2 = depth.shape
            dyn = dyn[: 2 * h2, : 2 * w2].reshape(h2, 2, w2, 2).max(axis=(1, 3))
        gray = cv2.resize(gray, (depth.shape[1], depth.shape[0]), interpolation=cv2.INTER_AREA)
        fx, fy = fx / 2, fy / 2
        cx, cy = (cx + 0.5) / 2 - 0.5, (cy + 0.5) / 2 - 0.5
    return out


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of (H, W) ``img`` at float pixel coordinates (N,), inside the image."""
    u0 = np.floor(u).astype(np.int64)
    v0 = np.floor(v).astype(np.int64)
    fu = (u - u0).astype(np.float32)
    fv = (v - v0).astype(np.float32)
    a = img[v0, u0]
    b = img[v0, u0 + 1]
    c = img[v0 + 1, u0]
    d = img[v0 + 1, u0 + 1]
    return (a * (1 - fu) + b * fu) * (1 - fv) + (c * (1 - fu) + d * fu) * fv


def _huber_weights(r: np.ndarray, k: float = 1.345) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


@dataclass
class AlignResult:
    T_ref_cur: np.ndarray
    inlier_share: float
    """Share of the current frame's valid pixels (finest level) with a geometric match."""
    iterations: int
    hessian: np.ndarray | None = None
    """(6, 6) Gauss-Newton information of the finest level's last step, for the
    left perturbation ``T_ref_cur <- exp(xi) T_ref_cur``, xi = (rho, phi); None if
    no step was taken there."""
    support: float = 0.0
    """The same share, leaving out the pixels that land on a depth edge of the reference
    (depth but no normal): those grow as the image shrinks (at 128x96 they take most of
    a frame), so ``inlier_share`` falls with the resolution and this does not (0.21 ->
    0.59 between consecutive 128x96 synthetic frames; +0.02 on 640x480 TUM frames).
    Pixels falling outside the reference or on its holes and masked movers still count
    as unmatched: they are what a crowd hides."""


@dataclass(frozen=True)
class AlignConfig:
    """The alignment's settings: those of ``slam.tracking`` (:class:`TrackingConfig`
    documents them and holds their defaults), as tuples."""

    iterations: tuple[int, ...]
    """Gauss-Newton iterations per level, coarsest first."""
    sigma_geo_m: float
    sigma_photo: float
    photo_weight: float
    max_points: int
    gate_m: tuple[float, ...]

    @classmethod
    def from_tracking(cls, cfg: TrackingConfig) -> AlignConfig:
        return cls(
            tuple(cfg.iterations),
            cfg.sigma_geo_m,
            cfg.sigma_photo,
            cfg.photo_weight,
            cfg.max_points,
            tuple(cfg.gate_m),
        )


@dataclass
class Anchors:
    """Sparse correspondences that join the dense terms as reprojection residuals:
    current-frame points and where the reference saw them (feature matches,
    :mod:`nidtools.slam.features`). Each contributes ``pi(T_ref_cur p) - x_ref`` in
    normalised image coordinates (``((u - cx) / fx, (v - cy) / fy)``, so one set serves
    every pyramid level), divided by ``sigma``, with a Huber weight times ``weight``.

    Attributes:
        points_cur: (M, 3) camera frame of the current view, metres.
        xy_ref: (M, 2) normalised image coordinates in the reference view.
        sigma: noise of ``xy_ref`` (pixels / focal length).
        weight: each residual's weight against one dense residual's.
    """

    points_cur: np.ndarray
    xy_ref: np.ndarray
    sigma: float
    weight: float


def _anchor_system(T: np.ndarray, anchors: Anchors) -> tuple[np.ndarray, np.ndarray] | None:
    """(6, 6) normal matrix and (6,) gradient of the anchors' residuals at ``T``."""
    q = anchors.points_cur.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    front = q[:, 2] > 1e-3
    if front.sum() < 3:
        return None
    q, obs = q[front], anchors.xy_ref[front].astype(np.float64)
    iz = 1.0 / q[:, 2]
    r = np.concatenate([q[:, 0] * iz - obs[:, 0], q[:, 1] * iz - obs[:, 1]]) / anchors.sigma
    zero = np.zeros_like(iz)
    a = np.concatenate(
        [
            np.stack([iz, zero, -q[:, 0] * iz**2], axis=1),
            np.stack([zero, iz, -q[:, 1] * iz**2], axis=1),
        ]
    )
    qq = np.concatenate([q, q])
    J = np.concatenate([a, np.cross(qq, a)], axis=1) / anchors.sigma
    w = _huber_weights(r) * anchors.weight
    return (J * w[:, None]).T @ J, (J * w[:, None]).T @ r


def align(
    ref: list[Level],
    cur: list[Level],
    T_ref_cur: np.ndarray,
    cfg: AlignConfig | None = None,
    anchors: Anchors | None = None,
) -> AlignResult:
    """Estimate ``T_ref_cur`` (4, 4) starting from the given guess.

    Args:
        ref, cur: pyramids of the same levels, finest first (from :func:`build_pyramid`).
        T_ref_cur: initial guess, e.g. from a constant-velocity motion model.
        cfg: settings; None takes ``slam.tracking``'s defaults.
        anchors: sparse correspondences added to every step (None: dense terms only).
    """
    cfg = cfg or AlignConfig.from_tracking(TrackingConfig())
    T = np.asarray(T_ref_cur, dtype=np.float64).copy()
    n_levels = len(ref)
    iters = (
        list(cfg.iterations)[-n_levels:]
        if len(cfg.iterations) >= n_levels
        else ([cfg.iterations[0]] * (n_levels - len(cfg.iterations)) + list(cfg.iterations))
    )
    gates = (
        list(cfg.gate_m)[-n_levels:]
        if len(cfg.gate_m) >= n_levels
        else ([cfg.gate_m[0]] * (n_levels - len(cfg.gate_m)) + list(cfg.gate_m))
    )
    total = 0
    inlier_share = support = 0.0
    hessian = None
    for li in range(n_levels - 1, -1, -1):  # coarse to fine
        r_lvl, c_lvl = ref[li], cur[li]
        H, W = r_lvl.shape
        valid = c_lvl.depth_m > 0
        vs, us = np.nonzero(valid)
        step = max(1, int(np.ceil(len(vs) / cfg.max_points)))
        vs, us = vs[::step], us[::step]
        p = c_lvl.vertex[vs, us].astype(np.float64)
        i_cur = c_lvl.gray[vs, us]
        for _ in range(iters[n_levels - 1 - li]):
            total += 1
            q = p @ T[:3, :3].T + T[:3, 3]
            z = q[:, 2]
            front = z > 1e-3
            zs = np.where(front, z, 1.0)
            u = r_lvl.fx * q[:, 0] / zs + r_lvl.cx
            v = r_lvl.fy * q[:, 1] / zs + r_lvl.cy
            inside = front & (u >= 0) & (u < W - 1) & (v >= 0) & (v < H - 1)
            idx = np.nonzero(inside)[0]
            if idx.size < 30:
                break
            ui, vi = u[idx], v[idx]
            qi = q[idx]
            # Geometric term: nearest reference pixel.
            un = np.rint(ui).astype(np.int64)
            vn = np.rint(vi).astype(np.int64)
            n_ref = r_lvl.normal[vn, un].astype(np.float64)
            v_ref = r_lvl.vertex[vn, un].astype(np.float64)
            d_ref = r_lvl.depth_m[vn, un]
            has_normal = np.abs(n_ref).sum(1) > 0
            geo_ok = (
                (d_ref > 0) & has_normal & (np.abs(qi[:, 2] - d_ref) < gates[n_levels - 1 - li])
            )
            r_g = np.einsum("ij,ij->i", n_ref, qi - v_ref)[geo_ok] / cfg.sigma_geo_m
            n_g = n_ref[geo_ok]
            q_g = qi[geo_ok]
            J_g = np.concatenate([n_g, np.cross(q_g, n_g)], axis=1) / cfg.sigma_geo_m
            w_g = _huber_weights(r_g)
            # Photometric term: bilinear intensity and gradient in the reference.
            i_ref = _bilinear(r_lvl.gray, ui, vi)
            gxs = _bilinear(r_lvl.grad_x, ui, vi).astype(np.float64)
            gys = _bilinear(r_lvl.grad_y, ui, vi).astype(np.float64)
            zi = qi[:, 2]
            a = np.stack(
                [
                    gxs * r_lvl.fx / zi,
                    gys * r_lvl.fy / zi,
                    -(gxs * r_lvl.fx * qi[:, 0] + gys * r_lvl.fy * qi[:, 1]) / zi**2,
                ],
                axis=1,
            )
            r_p = (i_ref - i_cur[idx]).astype(np.float64) / cfg.sigma_photo
            J_p = np.concatenate([a, np.cross(qi, a)], axis=1) / cfg.sigma_photo
            w_p = _huber_weights(r_p) * cfg.photo_weight
            if r_lvl.dynamic is not None:  # no photometric match on the reference's movers
                w_p = w_p * ~r_lvl.dynamic[vn, un]
            Hm = (J_g * w_g[:, None]).T @ J_g + (J_p * w_p[:, None]).T @ J_p
            b = (J_g * w_g[:, None]).T @ r_g + (J_p * w_p[:, None]).T @ r_p
            if anchors is not None:
                extra = _anchor_system(T, anchors)
                if extra is not None:
                    Hm, b = Hm + extra[0], b + extra[1]
            try:
                xi = -np.linalg.solve(Hm + 1e-6 * np.eye(6), b)
            except np.linalg.LinAlgError:
                break
            if not np.all(np.isfinite(xi)) or np.linalg.norm(xi) > 0.5:
                break  # diverging: keep the last good estimate
            T = se3_exp(xi) @ T
            if li == 0:
                hessian = Hm
            inlier_share = float(geo_ok.sum()) / max(len(p), 1)
            comparable = len(p) - int(((d_ref > 0) & ~has_normal).sum())
            support = (
                float(geo_ok.sum()) / comparable if comparable >= 0.1 * len(p) else inlier_share
            )
            if np.linalg.norm(xi[:3]) < 1e-5 and np.linalg.norm(xi[3:]) < 1e-5:
                break
    return AlignResult(orthonormalize_pose(T), inlier_share, total, hessian, support)
