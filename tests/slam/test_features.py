"""ORB + RANSAC PnP against a keyframe, on real TUM frames with motion-capture poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nidtools.config import FeatureConfig
from nidtools.datasets import open_sequence
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.features import FeatureExtractor, FeatureView, match, solve_pnp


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


def _opencv_match(ref, cur, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """The matching rule with OpenCV's brute-force matcher (the reference)."""
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = bf.knnMatch(cur.descriptors, ref.descriptors, k=2)
    best = np.array(
        [(m[0].queryIdx, m[0].trainIdx, m[0].distance, m[1].distance) for m in knn],
        dtype=np.float64,
    )
    keep = best[:, 2] < ratio * best[:, 3]
    i_cur, i_ref = best[keep, 0].astype(np.int64), best[keep, 1].astype(np.int64)
    back = bf.match(ref.descriptors[i_ref], cur.descriptors)
    mutual = np.array([b.trainIdx for b in back], dtype=np.int64) == i_cur
    return i_ref[mutual], i_cur[mutual]


def _view(descriptors: np.ndarray) -> FeatureView:
    n = len(descriptors)
    return FeatureView(
        np.zeros((n, 2), np.float32), descriptors, np.zeros((n, 3), np.float32), np.ones(n, bool)
    )


@pytest.mark.parametrize("seed", range(3))
def test_matching_is_opencvs_brute_force_ties_included(seed):
    rng = np.random.default_rng(seed)
    # Few distinct bytes and near-copies: many equal distances, both nearest and second.
    ref = rng.choice(np.array([0, 1, 3, 255], np.uint8), size=(300, 32))
    cur = ref[rng.integers(0, 300, 400)].copy()
    flip = rng.random(cur.shape) < 0.05
    cur[flip] ^= rng.integers(0, 256, int(flip.sum()), dtype=np.uint8)
    ours = match(_view(ref), _view(cur), 0.8)
    theirs = _opencv_match(_view(ref), _view(cur), 0.8)
    assert len(ours[0]) > 50
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_matching_real_frames_is_opencvs(pair):
    cam, a, b = pair
    ex = FeatureExtractor(cam, FeatureConfig())
    fa = ex.extract(a.color_rgb, a.depth_m, None)
    fb = ex.extract(b.color_rgb, b.depth_m, None)
    ours, theirs = match(fa, fb, 0.8), _opencv_match(fa, fb, 0.8)
    assert len(ours[0]) > 100
    for x, y in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(x, y)
