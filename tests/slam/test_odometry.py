"""Dense RGB-D alignment recovers a known motion between two rendered views."""

import numpy as np
import pytest

from nidtools.camera import PinholeCamera
from nidtools.config import SynthConfig
from nidtools.geometry import invert_pose, se3_exp, so3_log
from nidtools.slam.odometry import align, build_pyramid
from nidtools.synth.render import Renderer
from nidtools.synth.scene import build_scene, camera_path
from nidtools.synth.sensor import exact_depth

CAM = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)


@pytest.fixture(scope="module")
def renderer():
    return Renderer(build_scene(SynthConfig(actors=0, seed=1)), CAM)


def _view(renderer, T):
    out = renderer.render(T, 0.0)
    color = (np.clip(out.color, 0, 1) * 255).astype(np.uint8)
    return color, exact_depth(out.depth_m, 0.3, 6.0)


@pytest.mark.parametrize(
    "motion",
    [
        np.array([0.02, -0.01, 0.015, 0.01, -0.04, 0.02]),  # 2.5 cm, 2.6 deg
        np.array([-0.01, 0.0, 0.03, 0.0, 0.09, -0.03]),
    ],  # 3.2 cm, 5.4 deg: fast rotation
)
def test_recovers_a_known_relative_pose(renderer, motion):
    T0 = camera_path(SynthConfig(seed=1), np.array([0.5]))[0]
    T_ref_cur_true = se3_exp(motion)
    T1 = T0 @ T_ref_cur_true
    c0, d0 = _view(renderer, T0)
    c1, d1 = _view(renderer, T1)
    ref = build_pyramid(c0, d0, CAM, 3, first_level=0)
    cur = build_pyramid(c1, d1, CAM, 3, first_level=0)
    res = align(ref, cur, np.eye(4))
    err = invert_pose(T_ref_cur_true) @ res.T_ref_cur
    assert np.linalg.norm(err[:3, 3]) < 0.002  # metres
    assert np.rad2deg(np.linalg.norm(so3_log(err[:3, :3]))) < 0.1
    assert res.inlier_share > 0.5  # the views overlap partly


def test_identity_for_identical_frames(renderer):
    T0 = camera_path(SynthConfig(seed=1), np.array([1.0]))[0]
    c, d = _view(renderer, T0)
    pyr = build_pyramid(c, d, CAM, 3, first_level=0)
    res = align(pyr, pyr, np.eye(4))
    np.testing.assert_allclose(res.T_ref_cur, np.eye(4), atol=1e-6)
