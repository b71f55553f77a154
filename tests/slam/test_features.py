"""ORB + RANSAC PnP against a keyframe, on real TUM frames with motion-capture poses."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.config import FeatureConfig
from nidtools.datasets import open_sequence
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.features import FeatureExtractor, solve_pnp


@pytest.fixture
def pair(fr1_xyz):
    seq = open_sequence(fr1_xyz)
    a, b = seq[0], seq[6]
    return seq.camera, a, b


def _gap(T_a, T_b) -> tuple[float, float]:
    d = invert_pose(T_a) @ T_b
    return float(np.linalg.norm(d[:3, 3])), float(rotation_angle_deg(d[None, :3, :3])[0])


def test_pnp_finds_the_motion_capture_pose_between_two_real_frames(pair):
    cam, a, b = pair
    ex = FeatureExtractor(cam, FeatureConfig())
    fa = ex.extract(a.color_rgb, a.depth_m, None)
    fb = ex.extract(b.color_rgb, b.depth_m, None)
    assert len(fa) > 500 and fa.has_depth.mean() > 0.6
    pnp = solve_pnp(fa, fb, cam, FeatureConfig())
    assert pnp is not None and pnp.inliers > 100
    true = invert_pose(a.T_world_cam) @ b.T_world_cam
    gap_m, gap_deg = _gap(true, pnp.T_ref_cur)
    moved_m, _ = _gap(np.eye(4), true)
    assert moved_m > 0.02  # the frames are apart ...
    assert gap_m < 0.015 and gap_deg < 0.8  # ... and PnP finds how far


def test_no_keypoint_lies_on_or_near_the_mask(pair):
    cam, a, _ = pair
    cfg = FeatureConfig()
    mask = np.zeros(a.depth_m.shape, bool)
    mask[:, : cam.width // 2] = True
    f = FeatureExtractor(cam, cfg).extract(a.color_rgb, a.depth_m, mask)
    assert len(f) > 100
    assert f.keypoints_px[:, 0].min() >= cam.width // 2 + cfg.mask_dilate_px - 1


def test_too_few_matches_give_no_pose(pair):
    cam, a, b = pair
    ex = FeatureExtractor(cam, FeatureConfig())
    fa = ex.extract(a.color_rgb, a.depth_m, None)
    blank = np.full_like(b.color_rgb, 128)
    assert solve_pnp(fa, ex.extract(blank, b.depth_m, None), cam, FeatureConfig()) is None
