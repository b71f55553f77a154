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

import numpy as np

from nidtools.camera import DEPTH_NOISE_MODEL
from nidtools.config import TrackingConfig
from nidtools.geometry import orthonormalize_pose, se3_exp_left
from nidtools.jit import njit
from nidtools.slam.alignment.pyramid import Level

_NO_MOVERS = np.zeros((0, 0), dtype=bool)
"""The ``dynamic`` argument of :func:`_normal_equations` for a level without movers."""


@njit
def _huber(r: float, k: float = 1.345) -> float:
    """Huber weight of a normalised residual."""
    a = abs(r)
    return 1.0 if a <= k else k / a


Accumulator = tuple[float, ...]
"""27 floats: the upper triangle of a (6, 6) H row by row, then the (6,) b."""

_ZERO_ACC: Accumulator = (0.0,) * 27


@njit
def _accumulate(a: Accumulator, J: tuple, r: float, w: float) -> Accumulator:
    """``a`` plus one weighted residual ``r`` with the (6,) Jacobian ``J``: ``w J J^T``
    and ``w J r``, each entry ``a_k + (w J_i) J_j`` as a loop over a flat array adds it.
    A tuple, not an array: the compiled loop keeps it in registers rather than storing
    and reloading all 27 entries for every residual (0.94x the alignment kernel's time,
    bit-identical)."""
    j0, j1, j2, j3, j4, j5 = J
    w0, w1, w2, w3, w4, w5 = w * j0, w * j1, w * j2, w * j3, w * j4, w * j5
    return (  # H row by row (its upper triangle), then b
        a[0] + w0 * j0, a[1] + w0 * j1, a[2] + w0 * j2, a[3] + w0 * j3, a[4] + w0 * j4,
        a[5] + w0 * j5,
        a[6] + w1 * j1, a[7] + w1 * j2, a[8] + w1 * j3, a[9] + w1 * j4, a[10] + w1 * j5,
        a[11] + w2 * j2, a[12] + w2 * j3, a[13] + w2 * j4, a[14] + w2 * j5,
        a[15] + w3 * j3, a[16] + w3 * j4, a[17] + w3 * j5,
        a[18] + w4 * j4, a[19] + w4 * j5,
        a[20] + w5 * j5,
        a[21] + w0 * r, a[22] + w1 * r, a[23] + w2 * r, a[24] + w3 * r, a[25] + w4 * r,
        a[26] + w5 * r,
    )  # fmt: skip


@njit
def _unpack(acc: Accumulator) -> tuple[np.ndarray, np.ndarray]:
    """The symmetric (6, 6) H and the (6,) b of an :func:`_accumulate` tuple."""
    Hm = np.empty((6, 6))
    b = np.empty(6)
    k = 0
    for i in range(6):
        for j in range(i, 6):
            Hm[i, j] = Hm[j, i] = acc[k]
            k += 1
        b[i] = acc[21 + i]
    return Hm, b


@njit
def _moved(T: np.ndarray, x: float, y: float, z: float) -> tuple[float, float, float]:
    """The point (x, y, z) moved by the (4, 4) transform ``T``."""
    return (
        T[0, 0] * x + T[0, 1] * y + T[0, 2] * z + T[0, 3],
        T[1, 0] * x + T[1, 1] * y + T[1, 2] * z + T[1, 3],
        T[2, 0] * x + T[2, 1] * y + T[2, 2] * z + T[2, 3],
    )


@njit
def _jacobian(a: tuple[float, float, float], q: tuple[float, float, float], scale: float) -> tuple:
    """``[a, q x a] * scale``: the (6,) Jacobian, for the left perturbation (rho, phi), of
    a residual whose gradient with respect to the moved point ``q`` is ``a``."""
    ax, ay, az = a
    qx, qy, qz = q
    return (
        ax * scale, ay * scale, az * scale,
        (qy * az - qz * ay) * scale, (qz * ax - qx * az) * scale, (qx * ay - qy * ax) * scale,
    )  # fmt: skip


@njit
def _bilinear(img: np.ndarray, u0: int, v0: int, w: tuple[float, float, float, float]) -> float:
    """``img`` at a point of the pixel square (u0, v0)-(u0 + 1, v0 + 1), with the corner
    weights ``w`` (top left, top right, bottom left, bottom right)."""
    return (
        w[0] * img[v0, u0] + w[1] * img[v0, u0 + 1] + w[2] * img[v0 + 1, u0]
        + w[3] * img[v0 + 1, u0 + 1]
    )  # fmt: skip


@njit
def _normal_equations(
    p: np.ndarray,
    i_cur: np.ndarray,
    T: np.ndarray,
    depth: np.ndarray,
    normal: np.ndarray,
    vertex: np.ndarray,
    gray: np.ndarray,
    grad_x: np.ndarray,
    grad_y: np.ndarray,
    dynamic: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    gate_m: float,
    sigma_geo_m: float,
    sigma_photo: float,
    photo_weight: float,
    depth_noise: float = 0.0,
    gain: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, int, int, int, float, float]:
    """One Gauss-Newton step's (6, 6) normal matrix and (6,) gradient, in one pass.

    Each current point ``p`` (N, 3, metres, current camera) with intensity ``i_cur``
    (N,) is moved by ``T`` (4, 4, T_ref_cur) and projected into the reference level
    (its arrays, and ``dynamic``: (H, W) bool, or (0, 0) for none). Inside the image it
    adds a point-to-plane residual against the nearest reference pixel (where that has
    depth within ``gate_m`` and a normal) and a photometric one at the bilinear sample,
    each Huber-weighted; the Jacobians are those of the left perturbation
    ``exp(xi) T``, xi = (rho, phi): ``[n, q x n]`` and ``[a, q x a]`` with ``a`` the
    intensity gradient through the projection.

    The point-to-plane residual's sigma is ``sqrt(sigma_geo_m^2 + depth_noise^2
    (sigma(z_cur)^2 + sigma(z_ref)^2))`` with the sensor's axial noise ``sigma(z)``
    (:data:`DEPTH_NOISE_MODEL`; ``depth_noise`` 0: ``sigma_geo_m`` alone), and the
    photometric residual compares the reference with ``gain`` times the current
    intensity (the exposure ratio of the two frames, :func:`_align_level`).

    Returns:
        ``(H, b, inside, matched, edge, ref_sum, cur_sum)``: the system, how many
        points landed inside the image, had a geometric match, and fell on a reference
        pixel with depth but no normal (a depth edge), and the Huber-weighted sums of
        the reference and current intensities of the photometric terms (their ratio is
        the next step's gain).
    """
    fx, fy, cx, cy = intrinsics
    isg, isp = 1.0 / sigma_geo_m, 1.0 / sigma_photo  # multiplications in the loop
    sg2, nk2 = sigma_geo_m * sigma_geo_m, depth_noise * depth_noise
    na, nb, nz0 = DEPTH_NOISE_MODEL
    ref_sum = cur_sum = 0.0
    Hr, Wr = depth.shape
    masked = dynamic.shape[0] > 0
    acc = _ZERO_ACC
    inside = matched = edge = 0
    for k in range(p.shape[0]):
        q = _moved(T, p[k, 0], p[k, 1], p[k, 2])
        qx, qy, qz = q
        if qz <= 1e-3:
            continue
        iz = 1.0 / qz
        u = fx * qx * iz + cx
        v = fy * qy * iz + cy
        if not (u >= 0 and u < Wr - 1 and v >= 0 and v < Hr - 1):
            continue
        inside += 1
        # Geometric term: the nearest reference pixel.
        un, vn = int(np.rint(u)), int(np.rint(v))
        d_ref = depth[vn, un]
        nx, ny, nz = normal[vn, un, 0], normal[vn, un, 1], normal[vn, un, 2]
        has_normal = abs(nx) + abs(ny) + abs(nz) > 0
        if d_ref > 0 and not has_normal:
            edge += 1
        if d_ref > 0 and has_normal and abs(qz - d_ref) < gate_m:
            matched += 1
            if nk2 > 0:  # both depths' axial noise
                s_cur = na + nb * (qz - nz0) * (qz - nz0)
                s_ref = na + nb * (d_ref - nz0) * (d_ref - nz0)
                isg = 1.0 / np.sqrt(sg2 + nk2 * (s_cur * s_cur + s_ref * s_ref))
            r = (
                nx * (qx - vertex[vn, un, 0])
                + ny * (qy - vertex[vn, un, 1])
                + nz * (qz - vertex[vn, un, 2])
            ) * isg
            acc = _accumulate(acc, _jacobian((nx, ny, nz), q, isg), r, _huber(r))
        # Photometric term: bilinear intensity and gradient (none on the reference's movers).
        if masked and dynamic[vn, un]:
            continue
        u0, v0 = int(np.floor(u)), int(np.floor(v))
        fu, fv = u - u0, v - v0
        w00, w01 = (1 - fu) * (1 - fv), fu * (1 - fv)
        w10, w11 = (1 - fu) * fv, fu * fv
        corners = (w00, w01, w10, w11)
        i_ref = _bilinear(gray, u0, v0, corners)
        gx = _bilinear(grad_x, u0, v0, corners)
        gy = _bilinear(grad_y, u0, v0, corners)
        ax, ay = gx * fx * iz, gy * fy * iz
        az = -(gx * fx * qx + gy * fy * qy) * (iz * iz)
        r = (i_ref - gain * i_cur[k]) * isp
        w = _huber(r)
        ref_sum += w * i_ref
        cur_sum += w * i_cur[k]
        acc = _accumulate(acc, _jacobian((ax, ay, az), q, isp), r, w * photo_weight)
    Hm, b = _unpack(acc)
    return Hm, b, inside, matched, edge, ref_sum, cur_sum


@njit
def _sample_points(
    depth: np.ndarray, vertex: np.ndarray, gray: np.ndarray, max_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """The points a level aligns: every ``step``-th pixel with depth in row-major order,
    ``step = ceil(valid / max_points)`` (a regular subsample of at most ``max_points``).

    Returns their (N, 3) float64 vertices (camera frame, metres) and (N,) intensities."""
    H, W = depth.shape
    n = 0
    for v in range(H):
        for u in range(W):
            n += depth[v, u] > 0
    step = max(1, -(-n // max_points))
    m = -(-n // step)
    p = np.empty((m, 3))
    i_cur = np.empty(m, np.float32)
    k = j = 0
    for v in range(H):
        for u in range(W):
            if depth[v, u] > 0:
                if k % step == 0:
                    p[j, 0], p[j, 1], p[j, 2] = vertex[v, u, 0], vertex[v, u, 1], vertex[v, u, 2]
                    i_cur[j] = gray[v, u]
                    j += 1
                k += 1
    return p, i_cur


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
    gain: float = 1.0
    """The exposure ratio (reference over current intensity) the photometric terms
    settled at (1 without ``photo_gain``)."""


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
    depth_noise: float = 0.0
    photo_gain: bool = False

    @classmethod
    def from_tracking(cls, cfg: TrackingConfig) -> AlignConfig:
        return cls(
            tuple(cfg.iterations),
            cfg.sigma_geo_m,
            cfg.sigma_photo,
            cfg.photo_weight,
            cfg.max_points,
            tuple(cfg.gate_m),
            cfg.depth_noise,
            cfg.photo_gain,
        )


@dataclass
class Anchors:
    """Sparse correspondences that join the dense terms as reprojection residuals:
    current-frame points and where the reference saw them (feature matches,
    :mod:`nidtools.slam.alignment.features`). Each contributes ``pi(T_ref_cur p) - x_ref`` in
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


@njit
def _add_anchor_terms(
    T: np.ndarray, points: np.ndarray, xy_ref: np.ndarray, sigma: float, weight: float,
    Hm: np.ndarray, b: np.ndarray,
) -> None:  # fmt: skip
    """Add the anchors' reprojection residuals at ``T`` (see :class:`Anchors`) to the
    normal equations (``Hm`` (6, 6), ``b`` (6,)); nothing if fewer than 3 lie in front."""
    moved = np.empty((points.shape[0], 3))
    front = 0
    for m in range(points.shape[0]):
        moved[m, 0], moved[m, 1], moved[m, 2] = _moved(T, points[m, 0], points[m, 1], points[m, 2])
        front += moved[m, 2] > 1e-3
    if front < 3:
        return
    # H's terms from zero, b's added to the dense terms' b in order.
    acc = _ZERO_ACC[:21] + (b[0], b[1], b[2], b[3], b[4], b[5])
    for m in range(points.shape[0]):
        qx, qy, qz = moved[m, 0], moved[m, 1], moved[m, 2]
        if qz <= 1e-3:
            continue
        iz = 1.0 / qz
        for axis in range(2):  # x, then y: d(q_axis / qz) / dq, then its rotation part
            a0, a1 = (iz, 0.0) if axis == 0 else (0.0, iz)
            a2 = -(qx if axis == 0 else qy) * iz * iz
            r = ((qx if axis == 0 else qy) * iz - xy_ref[m, axis]) / sigma
            J = (
                a0 / sigma, a1 / sigma, a2 / sigma, (qy * a2 - qz * a1) / sigma,
                (qz * a0 - qx * a2) / sigma, (qx * a1 - qy * a0) / sigma,
            )  # fmt: skip
            acc = _accumulate(acc, J, r, _huber(r) * weight)
    H_anchors, b[:] = _unpack(acc)
    Hm += H_anchors


@njit
def _solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """``A x = b`` by Gaussian elimination with partial pivoting (LAPACK's gesv
    algorithm); ``(x, False)`` for a singular ``A``."""
    n = b.shape[0]
    M = A.copy()
    x = b.copy()
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[piv, c]):
                piv = r
        if M[piv, c] == 0.0:
            return x, False
        if piv != c:
            for j in range(n):
                M[c, j], M[piv, j] = M[piv, j], M[c, j]
            x[c], x[piv] = x[piv], x[c]
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            for j in range(c, n):
                M[r, j] -= f * M[c, j]
            x[r] -= f * x[c]
    for c in range(n - 1, -1, -1):
        acc = x[c]
        for j in range(c + 1, n):
            acc -= M[c, j] * x[j]
        x[c] = acc / M[c, c]
    return x, True


@njit
def _align_level(
    p: np.ndarray,
    i_cur: np.ndarray,
    T: np.ndarray,
    ref: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    dynamic: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    iterations: int,
    terms: tuple[float, float, float, float, float],
    anchor_points: np.ndarray,
    anchor_xy: np.ndarray,
    anchor_terms: tuple[float, float],
    gain: float,
    fit_gain: bool,
) -> tuple[np.ndarray, int, np.ndarray, bool, float, float, float]:
    """Gauss-Newton steps at one pyramid level (see :func:`align`).

    ``ref``: the reference level's (depth, normal, vertex, gray, grad_x, grad_y);
    ``terms``: (gate_m, sigma_geo_m, sigma_photo, photo_weight, depth_noise); anchors:
    (M, 3) points and (M, 2) observations (M = 0 for none), ``anchor_terms`` their
    (sigma, weight); ``gain``: the exposure ratio to start from, refitted after every
    step when ``fit_gain`` (the ratio of the Huber-weighted reference and current
    intensities the step compared, within [1/2, 2]). Stops early on too few points, a
    singular or diverging step, or convergence.

    Returns:
        ``(T, steps, H, stepped, inlier_share, support, gain)``: the estimate, the
        steps tried, the last accepted step's (6, 6) system, whether any step was
        accepted, the last accepted step's match shares (see :class:`AlignResult`) and
        the gain.
    """
    depth, normal, vertex, gray, grad_x, grad_y = ref
    gate_m, sigma_geo_m, sigma_photo, photo_weight, depth_noise = terms
    n = p.shape[0]
    steps = 0
    hessian = np.zeros((6, 6))
    stepped = False
    inlier_share = support = 0.0
    damping = 1e-6 * np.eye(6)
    for _ in range(iterations):
        steps += 1
        Hm, b, inside, matched, edge, ref_sum, cur_sum = _normal_equations(
            p, i_cur, T, depth, normal, vertex, gray, grad_x, grad_y, dynamic, intrinsics,
            gate_m, sigma_geo_m, sigma_photo, photo_weight, depth_noise, gain,
        )  # fmt: skip
        if inside < 30:
            break
        if fit_gain and cur_sum > 0:
            gain = min(max(ref_sum / cur_sum, 0.5), 2.0)
        if anchor_points.shape[0] > 0:
            _add_anchor_terms(T, anchor_points, anchor_xy, *anchor_terms, Hm, b)
        xi, ok = _solve(Hm + damping, b)
        if not ok:
            break
        xi = -xi
        if not np.all(np.isfinite(xi)) or np.sqrt(np.sum(xi * xi)) > 0.5:
            break  # diverging: keep the last good estimate
        T = se3_exp_left(xi, T)
        hessian, stepped = Hm, True
        inlier_share = matched / max(n, 1)
        comparable = n - edge
        support = matched / comparable if comparable >= 0.1 * n else inlier_share
        if np.sqrt(np.sum(xi[:3] ** 2)) < 1e-5 and np.sqrt(np.sum(xi[3:] ** 2)) < 1e-5:
            break
    return T, steps, hessian, stepped, inlier_share, support, gain


_NO_ANCHORS = (np.zeros((0, 3)), np.zeros((0, 2)), (1.0, 0.0))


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
    gain = 1.0
    hessian = None
    anchor_args = _NO_ANCHORS
    if anchors is not None:
        anchor_args = (
            np.ascontiguousarray(anchors.points_cur, dtype=np.float64),
            np.ascontiguousarray(anchors.xy_ref, dtype=np.float64),
            (float(anchors.sigma), float(anchors.weight)),
        )
    for li in range(n_levels - 1, -1, -1):  # coarse to fine
        r_lvl, c_lvl = ref[li], cur[li]
        p, i_cur = _sample_points(c_lvl.depth_m, c_lvl.vertex, c_lvl.gray, cfg.max_points)
        dynamic = _NO_MOVERS if r_lvl.dynamic is None else r_lvl.dynamic
        ref_arrays = (
            r_lvl.depth_m, r_lvl.normal, r_lvl.vertex, r_lvl.gray, r_lvl.grad_x, r_lvl.grad_y
        )  # fmt: skip
        terms = (
            float(gates[n_levels - 1 - li]),
            float(cfg.sigma_geo_m),
            float(cfg.sigma_photo),
            float(cfg.photo_weight),
            float(cfg.depth_noise),
        )
        T, steps, H_lvl, stepped, share, sup, gain = _align_level(
            p,
            i_cur,
            T,
            ref_arrays,
            dynamic,
            (float(r_lvl.fx), float(r_lvl.fy), float(r_lvl.cx), float(r_lvl.cy)),
            int(iters[n_levels - 1 - li]),
            terms,
            *anchor_args,
            gain,
            bool(cfg.photo_gain),
        )
        total += steps
        if stepped:
            inlier_share, support = share, sup
            if li == 0:
                hessian = H_lvl
    return AlignResult(orthonormalize_pose(T), inlier_share, total, hessian, support, gain)
