"""Background inpainting on rendered views with exact ground truth."""

import numpy as np
import pytest
from scipy import ndimage

from nidtools.camera import PinholeCamera
from nidtools.config import SynthConfig
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.mapping.inpaint import inpaint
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


def _box_case(box_in_nearest: bool):
    """A wall at 3 m seen by two keyframes; a 10x10 px box at 1.5 m seen by one of them
    (the nearest, processed first, or the farther, processed last). Returns the result
    and the current view's pixels where the box projects (exact: a sideways offset)."""
    cam = PinholeCamera(40, 30, 30.0, 30.0, 19.5, 14.5)
    wall = np.full((cam.height, cam.width), 3.0, np.float32)
    box = wall.copy()
    box[10:20, 15:25] = 1.5
    offsets = (0.05, 0.4)  # metres to the right of the current camera
    depths = (box, wall) if box_in_nearest else (wall, box)
    gray = np.zeros((cam.height, cam.width, 3), np.uint8)
    kfs = []
    for i, (dx, d) in enumerate(zip(offsets, depths, strict=True)):
        T = np.eye(4)
        T[0, 3] = dx
        kfs.append(Keyframe(i, float(i), gray + 100 * i, d, T))
    mask = np.ones((cam.height, cam.width), bool)
    res = inpaint(gray, wall, mask, np.eye(4), cam, kfs)
    shift = round(cam.fx * offsets[0 if box_in_nearest else 1] / 1.5)  # u_cur = u_kf + fx dx / z
    expected = np.zeros_like(mask)
    expected[10:20, 15 + shift : 25 + shift] = True
    return res, expected


@pytest.mark.parametrize("box_in_nearest", [False, True], ids=["later", "earlier"])
def test_the_nearer_surface_wins_whichever_keyframe_saw_it(box_in_nearest):
    """A z-buffer across keyframes: the box's surface wins where it projects whether it
    came from the keyframe processed last (a later nearer surface replaces the wall) or
    first (a later farther one does not replace it); a last-writer-wins or a
    first-writer-wins merge fails one of the two cases."""
    res, expected = _box_case(box_in_nearest)
    assert res.filled_share > 0.8
    at_box = np.isclose(res.depth_m, 1.5, atol=0.01)
    assert at_box[expected].mean() >= 0.95  # nearly every pixel the box covers
    # ... and only those, give or take the one-pixel splat at its border.
    near_expected = ndimage.binary_dilation(expected, iterations=1)
    assert not (at_box & ~near_expected).any()
    assert np.isclose(res.depth_m[res.filled & ~near_expected], 3.0, atol=0.01).all()
