"""The compiled loops (``nidtools.jit``) against numpy references of the same math.

Each reference is the whole-array numpy code the loop replaced (issue 25), kept here as
the oracle: a pyramid level's normals and halving, a Gauss-Newton step's normal
equations, and the motion masks' z-buffer and seeds, on a rendered room with holes,
movers and depth edges.
"""

import numpy as np
import pytest

from nidtools.camera import PinholeCamera, depth_sigma_m
from nidtools.config import SynthConfig
from nidtools.geometry import invert_pose, se3_exp, se3_exp_left, transform_points
from nidtools.slam.alignment import odometry, pyramid
from nidtools.slam.tracking import motion_masks as motion
from nidtools.synth.render import Renderer
from nidtools.synth.scene import build_scene, camera_path
from nidtools.synth.sensor import exact_depth

CAM = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)


@pytest.fixture(scope="module")
def views():
    """Two rendered RGB-D views 3 cm / 4 degrees apart, with holes and a masked blob."""
    renderer = Renderer(build_scene(SynthConfig(actors=0, seed=3)), CAM)
    T0 = camera_path(SynthConfig(seed=3), np.array([0.3]))[0]
    T1 = T0 @ se3_exp(np.array([0.02, -0.01, 0.02, 0.03, -0.05, 0.02]))
    rng = np.random.default_rng(0)
    out = []
    for T in (T0, T1):
        r = renderer.render(T, 0.0)
        depth = exact_depth(r.depth_m, 0.3, 6.0).astype(np.float32)
        depth[rng.random(depth.shape) < 0.05] = 0  # sensor holes
        color = (np.clip(r.color, 0, 1) * 255).astype(np.uint8)
        out.append((color, depth, T))
    return out


# --------------------------------------------------------------- references
def _normal_map_ref(vertex, depth, max_jump_m=0.1):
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
    flip = np.sum(c * vertex[1:-1, 1:-1], axis=-1, keepdims=True) > 0
    n[1:-1, 1:-1] = np.where(flip, -c, c)
    return n


def _downsample_ref(depth):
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


def _bilinear_ref(img, u, v):
    u0, v0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    fu, fv = u - u0, v - v0
    a, b = img[v0, u0], img[v0, u0 + 1]
    c, d = img[v0 + 1, u0], img[v0 + 1, u0 + 1]
    return (a * (1 - fu) + b * fu) * (1 - fv) + (c * (1 - fu) + d * fu) * fv


def _normal_equations_ref(
    p, i_cur, T, lvl, gate, s_geo, s_photo, photo_weight, depth_noise=0.0, gain=1.0
):
    huber = lambda r: np.where(np.abs(r) <= 1.345, 1.0, 1.345 / np.maximum(np.abs(r), 1e-12))  # noqa: E731
    H, W = lvl.shape
    q = p @ T[:3, :3].T + T[:3, 3]
    front = q[:, 2] > 1e-3
    zs = np.where(front, q[:, 2], 1.0)
    u = lvl.fx * q[:, 0] / zs + lvl.cx
    v = lvl.fy * q[:, 1] / zs + lvl.cy
    idx = np.nonzero(front & (u >= 0) & (u < W - 1) & (v >= 0) & (v < H - 1))[0]
    ui, vi, qi = u[idx], v[idx], q[idx]
    un, vn = np.rint(ui).astype(np.int64), np.rint(vi).astype(np.int64)
    n_ref = lvl.normal[vn, un].astype(np.float64)
    v_ref = lvl.vertex[vn, un].astype(np.float64)
    d_ref = lvl.depth_m[vn, un]
    has_normal = np.abs(n_ref).sum(1) > 0
    geo_ok = (d_ref > 0) & has_normal & (np.abs(qi[:, 2] - d_ref) < gate)
    # Both depths' axial noise, in quadrature with s_geo (the sensor's model).
    z_c, z_r = qi[geo_ok, 2], d_ref[geo_ok].astype(np.float64)
    s_g = np.sqrt(s_geo**2 + depth_noise**2 * (depth_sigma_m(z_c) ** 2 + depth_sigma_m(z_r) ** 2))
    r_g = np.einsum("ij,ij->i", n_ref, qi - v_ref)[geo_ok] / s_g
    J_g = np.concatenate([n_ref[geo_ok], np.cross(qi[geo_ok], n_ref[geo_ok])], 1) / s_g[:, None]
    w_g = huber(r_g)
    i_ref = _bilinear_ref(lvl.gray.astype(np.float64), ui, vi)
    gx = _bilinear_ref(lvl.grad_x.astype(np.float64), ui, vi)
    gy = _bilinear_ref(lvl.grad_y.astype(np.float64), ui, vi)
    z = qi[:, 2]
    a = np.stack(
        [
            gx * lvl.fx / z,
            gy * lvl.fy / z,
            -(gx * lvl.fx * qi[:, 0] + gy * lvl.fy * qi[:, 1]) / z**2,
        ],
        axis=1,
    )
    r_p = (i_ref - gain * i_cur[idx]) / s_photo
    J_p = np.concatenate([a, np.cross(qi, a)], axis=1) / s_photo
    h_p = huber(r_p)
    if lvl.dynamic is not None:
        h_p = h_p * ~lvl.dynamic[vn, un]
    w_p = h_p * photo_weight
    Hm = (J_g * w_g[:, None]).T @ J_g + (J_p * w_p[:, None]).T @ J_p
    b = (J_g * w_g[:, None]).T @ r_g + (J_p * w_p[:, None]).T @ r_p
    edge = int(((d_ref > 0) & ~has_normal).sum())
    sums = float(h_p @ i_ref), float(h_p @ i_cur[idx])  # the next step's gain, as a ratio
    return Hm, b, len(idx), int(geo_ok.sum()), edge, *sums


def _predict_depth_ref(views, T_world_cam, camera):
    h, w = camera.height, camera.width
    pred = np.full(h * w, np.inf, dtype=np.float32)
    for depth, T_world_view in views:
        v, u = np.nonzero(depth > 0)
        p_view = camera.backproject(u, v, depth[v, u].astype(np.float64))
        p = transform_points(invert_pose(T_world_cam) @ T_world_view, p_view)
        uf, vf, ok = camera.project(p, min_depth_m=1e-3)
        uc, vc = np.rint(uf[ok]).astype(np.int64), np.rint(vf[ok]).astype(np.int64)
        zc = p[ok, 2].astype(np.float32)
        inside = (uc >= 0) & (uc < w) & (vc >= 0) & (vc < h)
        np.minimum.at(pred, vc[inside] * w + uc[inside], zc[inside])
    return pred.reshape(h, w)


def _in_some_view_ref(d, T_world_views, T_world_cam, camera):
    """(h, w) bool: pixels whose point (depth ``d``) lands inside some view's image."""
    h, w = d.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = d.astype(np.float64)
    p = np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], -1)
    seen = np.zeros((h, w), bool)
    for T_world_view in T_world_views:
        T = invert_pose(T_world_view) @ T_world_cam
        x, y, z3 = p[..., 0], p[..., 1], p[..., 2]
        q = [T[i, 0] * x + T[i, 1] * y + T[i, 2] * z3 + T[i, 3] for i in range(3)]
        with np.errstate(divide="ignore", invalid="ignore"):
            uc = np.rint(camera.fx * q[0] / q[2] + camera.cx)
            vc = np.rint(camera.fy * q[1] / q[2] + camera.cy)
        seen |= (q[2] > 1e-3) & (uc >= 0) & (uc < w) & (vc >= 0) & (vc < h)
    return seen


def _motion_mask_ref(depth_m, T_world_cam, views, camera, cfg, slack_px):
    """The motion mask as whole-array numpy passes (before its seeds were one loop)."""
    import cv2

    kernel3 = np.ones((3, 3), np.uint8)
    H, W = depth_m.shape
    s = cfg.stride
    small = motion._subsampled(camera, s)
    d = depth_m[::s, ::s]
    pred = _predict_depth_ref([(vd[::s, ::s], T) for vd, T in views], T_world_cam, small)
    eroded = cv2.erode(pred, kernel3, borderType=cv2.BORDER_REPLICATE)
    pred = np.where(~np.isfinite(pred), eroded, pred)
    pred[~np.isfinite(pred)] = 0
    r = max(int(slack_px / s) - 1, 0)
    near = pred
    if r > 0:
        p = np.where(pred > 0, pred, np.inf).astype(np.float32)
        box = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * r + 1, 2 * r + 1))
        near = np.where(pred > 0, cv2.erode(p, box, borderType=cv2.BORDER_REPLICATE), 0)
        near = near.astype(np.float32)
    tau = np.maximum(cfg.sigmas * np.sqrt(2.0) * depth_sigma_m(near), cfg.min_margin_m)
    tau = np.maximum(tau, cfg.margin_ratio * near.astype(np.float64))
    front = (d > 0) & (near > 0) & (d < near - tau)
    front = cv2.morphologyEx(front.astype(np.uint8), cv2.MORPH_OPEN, kernel3).astype(bool)
    if cfg.seeds_in_view:
        front &= _in_some_view_ref(d, [T for _, T in views], T_world_cam, small)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(front.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= cfg.min_region_share * d.size
    mask = keep[labels]
    if mask.any():
        weak = (d > 0) & ((pred <= 0) | (d < near - cfg.weak_ratio * tau))
        mask = motion._grow_to_depth_edges(mask, d, weak, cfg.grow_steps, cfg.edge_ratio)
    full = np.repeat(np.repeat(mask, s, axis=0), s, axis=1)[:H, :W]
    return full


# -------------------------------------------------------------------- tests
def test_normals_and_halving_match_the_numpy_reference(views):
    _, depth, _ = views[0]
    depth = depth.copy()
    depth[40:60, 50:80] += 0.3  # a depth jump: no normal across it
    vertex = pyramid._vertex_map(depth, CAM.fx, CAM.fy, CAM.cx, CAM.cy)
    np.testing.assert_allclose(
        pyramid._normal_map(vertex, depth), _normal_map_ref(vertex, depth), atol=1e-6
    )
    has = pyramid._normal_map(vertex, depth).any(-1)
    assert (has == _normal_map_ref(vertex, depth).any(-1)).all() and 0.5 < has.mean() < 0.99
    odd = depth[:119, :159]  # odd sizes drop the last row and column, as before
    np.testing.assert_allclose(pyramid._downsample_depth(odd), _downsample_ref(odd), rtol=1e-6)


@pytest.mark.parametrize("movers", [False, True])
def test_the_normal_equations_match_the_numpy_reference(views, movers):
    (c0, d0, T0), (c1, d1, T1) = views
    dynamic = np.zeros(d0.shape, bool)
    dynamic[30:70, 60:100] = movers
    ref = pyramid.build_pyramid(c0, d0, CAM, 1, 0, dynamic if movers else None)[0]
    cur = pyramid.build_pyramid(c1, d1, CAM, 1, 0)[0]
    vs, us = np.nonzero(cur.depth_m > 0)
    p = cur.vertex[vs, us].astype(np.float64)
    i_cur = cur.gray[vs, us]
    # Off the true pose by 1 cm and half a degree, so residuals and weights vary.
    T = se3_exp(np.array([0.01, 0.0, -0.005, 0.005, 0.0, 0.004])) @ invert_pose(T0) @ T1
    args = (0.1, 0.01, 0.03, 0.7, 2.0, 1.1)  # gate, sigmas, weight, depth noise, gain
    got = odometry._normal_equations(
        p, i_cur, T, ref.depth_m, ref.normal, ref.vertex, ref.gray, ref.grad_x, ref.grad_y,
        ref.dynamic if movers else odometry._NO_MOVERS, (ref.fx, ref.fy, ref.cx, ref.cy), *args,
    )  # fmt: skip
    want = _normal_equations_ref(p, i_cur, T, ref, *args)
    assert got[2:5] == want[2:5] and want[3] > 1000 and want[4] > 0
    np.testing.assert_allclose(got[5:], want[5:], rtol=1e-6)  # float32 images
    np.testing.assert_allclose(got[0], want[0], rtol=1e-9, atol=1e-6 * np.abs(want[0]).max())
    np.testing.assert_allclose(got[1], want[1], rtol=1e-9, atol=1e-6 * np.abs(want[1]).max())


@pytest.mark.parametrize("max_points", [1, 997, 10**6])
def test_the_sampled_points_match_the_numpy_selection(views, max_points):
    _, depth, _ = views[0]
    level = pyramid.build_pyramid(views[0][0], depth, CAM, 1, 0)[0]
    vs, us = np.nonzero(level.depth_m > 0)
    step = max(1, int(np.ceil(len(vs) / max_points)))
    vs, us = vs[::step], us[::step]
    p, i_cur = odometry._sample_points(level.depth_m, level.vertex, level.gray, max_points)
    assert p.dtype == np.float64 and len(p) == len(vs) <= max_points
    np.testing.assert_array_equal(p, level.vertex[vs, us].astype(np.float64))
    np.testing.assert_array_equal(i_cur, level.gray[vs, us])
    empty = odometry._sample_points(np.zeros_like(level.depth_m), level.vertex, level.gray, 5)
    assert empty[0].shape == (0, 3) and empty[1].shape == (0,)


def test_the_z_buffer_matches_the_numpy_reference(views):
    (_, d0, T0), (_, d1, T1) = views
    pairs = [(d0[::2, ::2], T0), (d1[::2, ::2], T1)]  # strided views, as motion masks pass
    small = motion._subsampled(CAM, 2)
    T_world_cam = T0 @ se3_exp(np.array([0.01, 0.02, -0.03, 0.02, 0.01, -0.03]))
    got = np.full((small.height, small.width), np.inf, np.float32)
    for depth, T in pairs:
        T_cam_view = invert_pose(T_world_cam) @ T
        motion._splat_nearest(got, depth, T_cam_view, (small.fx, small.fy, small.cx, small.cy))
    want = _predict_depth_ref(pairs, T_world_cam, small)
    assert np.isfinite(want).mean() > 0.5
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("slack_px", [0.0, 9.0])
@pytest.mark.parametrize("odd", [False, True])
def test_the_motion_mask_matches_the_numpy_reference(views, slack_px, odd):
    """Seeds, their tolerance window, hole filling and the upsampling (odd sizes cut the
    last small pixel's copies) as the numpy passes computed them, bit for bit."""
    from nidtools.config import MotionConfig

    (_, d0, T0), (_, d1, T1) = views
    depth = d1.copy()
    depth[40:75, 60:95] -= 0.6  # a mover in front of the room
    depth[20:24, 20:24] -= 0.6  # one too small to keep
    camera = CAM
    if odd:
        depth, d0 = depth[:119, :159], d0[:119, :159]
        camera = PinholeCamera(159, 119, CAM.fx, CAM.fy, CAM.cx, CAM.cy)
    cfg = MotionConfig()
    got = motion.motion_mask(depth, T1, [(d0, T0)], camera, cfg, slack_px)
    want = _motion_mask_ref(depth, T1, [(d0, T0)], camera, cfg, slack_px)
    assert 0.02 < want.mean() < 0.3  # the mover (its edge eaten by the slack window)
    np.testing.assert_array_equal(got, want)


def test_seeds_no_view_looked_at_are_dropped_as_the_numpy_reference_drops_them(views):
    """Seeds everywhere, two views turned 12 degrees away: those whose point lands
    outside both views' images (or behind them) go, the others stay, bit for bit."""
    (_, _, T0), (_, d1, T1) = views
    T_world_views = [T0 @ se3_exp(np.array([0.1, 0.0, 0.0, 0.0, np.radians(12), 0.0])), T0]
    T_world_cam = T1
    front = (d1 > 0).astype(np.uint8)
    got = front.copy()
    T_view_cams = np.stack([invert_pose(T) @ T_world_cam for T in T_world_views])
    motion._drop_unseen(got, d1, T_view_cams, (CAM.fx, CAM.fy, CAM.cx, CAM.cy))
    want = front.astype(bool) & _in_some_view_ref(d1, T_world_views, T_world_cam, CAM)
    assert 0.01 < (front.astype(bool) & ~want).mean() < 0.5  # some dropped, most kept
    np.testing.assert_array_equal(got.astype(bool), want)


def _grow_ref(mask, depth, allowed, steps, edge_ratio):
    import cv2

    valid = depth > 0
    for _ in range(steps):
        near = cv2.dilate(np.where(mask, depth, 0).astype(np.float32), np.ones((3, 3), np.uint8))
        ring = (near > 0) & ~mask
        ok = ring & (~valid | (allowed & (np.abs(depth - near) <= edge_ratio * near)))
        if not ok.any():
            break
        mask = mask | ok
    return mask


@pytest.mark.parametrize("steps", [1, 3, 40])
@pytest.mark.parametrize("large", [False, True])
def test_mask_growth_matches_the_numpy_reference(views, steps, large):
    """Small seeds, and a large one with holes that touches the image's border (its
    interior and border pixels are not on the rim the growth starts from)."""
    _, depth, _ = views[0]
    rng = np.random.default_rng(steps)
    allowed = rng.random(depth.shape) < 0.9
    mask = np.zeros(depth.shape, bool)
    mask[50:56, 70:75] = True
    mask[10, 10] = True
    if large:
        mask[30:, :60] = True
        mask[rng.random(depth.shape) < 0.02] = False
    got = motion._grow_to_depth_edges(mask, depth, allowed, steps, 0.04)
    want = _grow_ref(mask, depth, allowed, steps, 0.04)
    assert want.sum() > mask.sum() + steps  # it grows
    np.testing.assert_array_equal(got, want)


def test_grid_corners_and_their_scatter_match_the_tensor_versions():
    """The map's compiled corner pass and gradient scatter against the torch ops they
    replace for points without gradients (mapping)."""
    import torch

    from nidtools.slam.mapping.maps.feature_grid import FeatureGrid, interpolate

    grid = FeatureGrid(np.array([-1.0, -0.5, 0.2]), 0.16, (20, 12, 9), 16)
    rng = np.random.default_rng(0)
    lo, hi = grid.origin - 0.1, grid.origin + grid.extent_m + 0.1  # some outside: clamped
    pts = torch.from_numpy(rng.uniform(lo, hi, (5000, 3)).astype(np.float32))
    idx, w = grid.corners(pts)
    idx_t, w_t = grid.corners(pts.clone().requires_grad_(True))  # the tensor path
    assert torch.equal(idx, idx_t)
    assert torch.equal(w, w_t.detach())  # the same float32 operations, bit for bit
    g_out = torch.from_numpy(rng.normal(size=(5000, 16)).astype(np.float32))
    interpolate(grid.table, idx, w).backward(g_out)
    want = torch.zeros_like(grid.table)
    for k in range(8):
        want.index_add_(0, idx[:, k], g_out * w[:, k : k + 1])
    torch.testing.assert_close(grid.table.grad, want, rtol=1e-5, atol=1e-6)


def test_grid_contains_matches_the_tensor_comparisons():
    """The compiled box test against the float32 tensor comparisons it replaces, on
    points inside, outside, exactly on the box's faces (float32-rounded corners), one
    ulp past them, and NaN; and any leading shape."""
    import torch

    from nidtools.slam.mapping.maps.feature_grid import FeatureGrid

    grid = FeatureGrid(np.array([-1.03, -0.5, 0.2]), 0.16, (20, 12, 9), 4)
    lo = torch.as_tensor(grid.origin, dtype=torch.float32)
    hi = lo + torch.as_tensor(grid.extent_m, dtype=torch.float32)
    rng = np.random.default_rng(1)
    pts = rng.uniform(lo.numpy() - 0.2, hi.numpy() + 0.2, (4000, 3)).astype(np.float32)
    centre = (lo.numpy() + hi.numpy()) / 2
    inf = np.float32(np.inf)
    # Per axis, the box's centre with that one coordinate on a face, then one ulp past it.
    for a in range(3):
        for j, x in enumerate((lo[a], hi[a])):
            x = x.numpy()
            past = np.nextafter(x, -inf if j == 0 else inf)
            pts[4 * a + 2 * j], pts[4 * a + 2 * j + 1] = centre, centre
            pts[4 * a + 2 * j, a], pts[4 * a + 2 * j + 1, a] = x, past
    pts[12] = centre
    pts[12, 1] = np.nan
    points = torch.from_numpy(pts)
    want = ((points >= lo) & (points <= hi)).all(dim=1)
    got = grid.contains(points)
    assert got.dtype == torch.bool and torch.equal(got, want)
    assert got[0:12:2].all() and not got[1:13:2].any() and not got[12]
    assert 0 < int(want.sum()) < 4000
    assert torch.equal(grid.contains(points.reshape(40, 100, 3)), want.reshape(40, 100))
    assert torch.equal(grid.contains(points[13:].double()), want[13:])  # the tensor path


def _anchor_system_ref(T, points, xy, sigma, weight):
    q = points @ T[:3, :3].T + T[:3, 3]
    front = q[:, 2] > 1e-3
    q, obs = q[front], xy[front]
    iz = 1.0 / q[:, 2]
    r = np.concatenate([q[:, 0] * iz - obs[:, 0], q[:, 1] * iz - obs[:, 1]]) / sigma
    zero = np.zeros_like(iz)
    a = np.concatenate(
        [
            np.stack([iz, zero, -q[:, 0] * iz**2], axis=1),
            np.stack([zero, iz, -q[:, 1] * iz**2], axis=1),
        ]
    )
    J = np.concatenate([a, np.cross(np.concatenate([q, q]), a)], axis=1) / sigma
    w = np.where(np.abs(r) <= 1.345, 1.0, 1.345 / np.maximum(np.abs(r), 1e-12)) * weight
    return (J * w[:, None]).T @ J, (J * w[:, None]).T @ r


def test_anchor_terms_twist_exponential_and_solve_match_numpy():
    from nidtools.geometry import se3_exp

    rng = np.random.default_rng(4)
    points = rng.uniform([-1, -1, 0.5], [1, 1, 3], (200, 3))
    T = se3_exp(np.array([0.05, -0.02, 0.03, 0.1, -0.05, 0.02]))
    xy = (points @ T[:3, :3].T + T[:3, 3])[:, :2] / (points @ T[:3, :3].T + T[:3, 3])[:, 2:]
    xy += rng.normal(0, 0.01, xy.shape)  # some beyond the Huber knee
    points[:5, 2] = -1.0  # behind the camera: left out
    Hm, b = np.zeros((6, 6)), np.zeros(6)
    odometry._add_anchor_terms(T, points, xy, 0.005, 4.0, Hm, b)
    want_H, want_b = _anchor_system_ref(T, points, xy, 0.005, 4.0)
    np.testing.assert_allclose(Hm, want_H, rtol=1e-10, atol=1e-8 * np.abs(want_H).max())
    np.testing.assert_allclose(b, want_b, rtol=1e-10, atol=1e-8 * np.abs(want_b).max())
    few = np.zeros((6, 6))
    odometry._add_anchor_terms(T, points[:7], xy[:7], 0.005, 4.0, few, np.zeros(6))
    assert not few.any()  # 2 in front of the camera: no terms
    for xi in (np.array([0.1, 0.2, -0.3, 0.4, -0.2, 0.3]), np.array([1e-3, 0, 0, 1e-10, 0, 0])):
        np.testing.assert_allclose(se3_exp_left(xi, T), se3_exp(xi) @ T, atol=1e-14)
    A = want_H + np.eye(6)
    x, ok = odometry._solve(A, want_b)
    assert ok and np.allclose(x, np.linalg.solve(A, want_b), rtol=1e-10)
    assert not odometry._solve(np.zeros((6, 6)), want_b)[1]


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16])
def test_the_measured_depth_matches_the_numpy_reference(dtype):
    """Non-finite then negative values 0, the segmenter's pixels 0 in the masked copy."""
    from nidtools.slam.alignment import frame_depth

    rng = np.random.default_rng(1)
    depth = (rng.normal(size=(48, 64)) * 3).astype(dtype)
    depth[0, :4] = [np.nan, np.inf, -np.inf, -0.0]
    if dtype == np.float64:
        depth[0, 4] = 1e300  # too large for float32: inf after the cast, as numpy's
    mask = rng.random(depth.shape) < 0.3
    with np.errstate(over="ignore"):
        want = np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
    want[want < 0] = 0
    measured, masked = frame_depth.measured_and_masked(frame_depth.kernel_dtype(depth), mask)
    assert measured.dtype == masked.dtype == np.float32
    np.testing.assert_array_equal(measured, want)
    np.testing.assert_array_equal(np.signbit(measured), np.signbit(want))  # -0.0 kept
    np.testing.assert_array_equal(masked, np.where(mask, np.float32(0), want))
