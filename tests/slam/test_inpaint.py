"""Background inpainting on rendered views with exact ground truth."""

import numpy as np
import pytest

from nidtools.camera import PinholeCamera
from nidtools.config import SynthConfig
from nidtools.slam.inpaint import inpaint
from nidtools.slam.keyframes import Keyframe
from nidtools.synth.render import Renderer
from nidtools.synth.scene import build_scene, camera_path
from nidtools.synth.sensor import exact_depth

CAM = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)


@pytest.fixture(scope="module")
def views():
    cfg = SynthConfig(actors=0, seed=2)
    renderer = Renderer(build_scene(cfg), CAM)
    poses = camera_path(cfg, np.array([0.0, 0.3, 0.6, 1.0]))
    out = []
    for T in poses:
        r = renderer.render(T, 0.0)
        out.append(
            ((np.clip(r.color, 0, 1) * 255).astype(np.uint8), exact_depth(r.depth_m, 0.3, 6), T)
        )
    return out


def test_fills_a_masked_region_from_keyframes(views):
    color, depth, T = views[3]
    mask = np.zeros(depth.shape, bool)
    mask[30:90, 50:110] = True  # a person-sized hole
    kfs = [Keyframe(k, float(k), c, d, P) for k, (c, d, P) in enumerate(views[:3])]
    res = inpaint(color, depth, mask, T, CAM, kfs)
    assert res.masked == mask.sum() and res.filled_share > 0.9
    f = res.filled & (depth > 0)
    err = np.abs(res.depth_m[f] - depth[f])
    assert np.median(err) < 0.01  # metres
    mse = np.mean((res.color_rgb[f].astype(float) - color[f].astype(float)) ** 2)
    assert 10 * np.log10(255**2 / mse) > 20  # dB
    assert np.array_equal(res.color_rgb[~mask], color[~mask])  # nothing else changes
    assert (res.depth_m[mask & ~res.filled] == 0).all()


def test_nearer_surfaces_from_later_keyframes_win():
    cam = PinholeCamera(40, 30, 30.0, 30.0, 19.5, 14.5)
    H, W = 30, 30
    T_cur = np.eye(4)
    wall = np.full((cam.height, cam.width), 3.0, np.float32)
    k1 = np.eye(4)
    k1[0, 3] = 0.05  # the nearest keyframe saw only the wall
    k2 = np.eye(4)
    k2[0, 3] = 0.4  # a farther one also saw a box at 1.5 m in front of it
    d2 = wall.copy()
    d2[10:20, 15:25] = 1.5
    gray = np.zeros((cam.height, cam.width, 3), np.uint8)
    kfs = [Keyframe(0, 0.0, gray, wall, k1), Keyframe(1, 1.0, gray + 200, d2, k2)]
    mask = np.ones((cam.height, cam.width), bool)
    res = inpaint(gray, wall, mask, T_cur, cam, kfs)
    assert res.filled_share > 0.8
    # Where the box projects, its 1.5 m surface wins over the wall seen through it.
    assert np.isclose(res.depth_m[res.filled], 1.5, atol=0.01).sum() > 40
    assert (res.depth_m[res.filled] > 0).all() and H == W


def test_block_preselection_keeps_every_pixel_that_lands_in_the_box(views):
    """The coarse 8x8 pass may keep extra pixels but must never drop one that lands."""
    from nidtools.slam.inpaint import _candidate_pixels

    T_cur = views[3][2]
    for c, d, T_kf in views[:3]:
        kf = Keyframe(0, 0.0, c, d, T_kf)
        T = (np.linalg.inv(T_cur) @ T_kf).astype(np.float32)
        box = (30, 90, 50, 110)
        v, u = _candidate_pixels(kf, T, CAM, box)
        kept = np.zeros(d.shape, bool)
        kept[v, u] = True
        vv, uu = np.nonzero(d > 0)
        z = d[vv, uu]
        p = np.stack([(uu - CAM.cx) / CAM.fx * z, (vv - CAM.cy) / CAM.fy * z, z], 1)
        q = p @ T[:3, :3].T + T[:3, 3]
        uq = CAM.fx * q[:, 0] / q[:, 2] + CAM.cx
        vq = CAM.fy * q[:, 1] / q[:, 2] + CAM.cy
        lands = (q[:, 2] > 0.05) & (vq >= 30) & (vq <= 90) & (uq >= 50) & (uq <= 110)
        assert lands.sum() > 100  # the case is not trivial
        assert kept[vv[lands], uu[lands]].all()
        assert kept.sum() < (d > 0).sum()  # and the pass does cull
