"""ORB + RANSAC PnP against a keyframe, on real TUM frames with motion-capture poses."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from nidtools.config import FeatureConfig
from nidtools.datasets import open_sequence
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.alignment.features import (
    _FILL_BOX_PX,
    FeatureExtractor,
    FeatureView,
    _fill_masked,
    match,
    solve_pnp,
)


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
    assert gap_m < 0.006 and gap_deg < 0.8  # ... and PnP finds how far (2.7 mm, 0.46 deg)


def test_matches_moved_off_their_point_are_no_inliers_of_the_refined_pose(pair):
    """A third of the current frame's keypoints moved 31 px (their descriptors kept, so
    they still match): the pose holds and the inliers the anchors get are the untouched
    matches only (289 of the 301 untouched, measured), re-checked at the refined pose.
    Broken by dropping the reprojection re-check in ``solve_pnp``: all 431 matches."""
    cam, a, b = pair
    cfg = FeatureConfig()
    ex = FeatureExtractor(cam, cfg)
    fa = ex.extract(a.color_rgb, a.depth_m, None)
    fb = ex.extract(b.color_rgb, b.depth_m, None)
    moved = np.random.default_rng(0).random(len(fb)) < 0.35
    kp = fb.keypoints_px.copy()
    kp[moved] += np.float32([25, -18])
    fb = FeatureView(kp, fb.descriptors, fb.points_cam, fb.has_depth)
    pnp = solve_pnp(fa, fb, cam, cfg)
    assert pnp is not None
    i_ref, i_cur = match(fa, fb, cfg.ratio)
    i_ref, i_cur = i_ref[fa.has_depth[i_ref]], i_cur[fa.has_depth[i_ref]]
    untouched = int((~moved[i_cur]).sum())
    assert pnp.matches == len(i_ref) and untouched < 0.75 * pnp.matches
    assert 0.9 * untouched <= pnp.inliers <= untouched
    moved_ref_px = fa.keypoints_px[i_ref[moved[i_cur]]]
    hit = (np.abs(pnp.ref_px[:, None] - moved_ref_px[None]).sum(-1) < 1e-3).any(1)
    assert not hit.any()
    true = invert_pose(a.T_world_cam) @ b.T_world_cam
    gap_m, gap_deg = _gap(true, pnp.T_ref_cur)
    assert gap_m < 0.006 and gap_deg < 0.8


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


def test_masked_pixels_are_filled_with_the_mean_of_the_static_pixels_around_them():
    rng = np.random.default_rng(3)
    gray = rng.integers(0, 256, (60, 80), dtype=np.uint8)
    dynamic = np.zeros(gray.shape, bool)
    dynamic[5:55, 10:60] = True  # its centre has no static pixel within the box
    dynamic[55:, 70:] = True
    out = _fill_masked(gray, dynamic)
    r = _FILL_BOX_PX // 2
    static = ~dynamic
    mean = gray[static].mean()
    expected = gray.astype(np.float64)
    for v, u in zip(*np.nonzero(dynamic), strict=True):
        window = np.s_[max(v - r, 0) : v + r + 1, max(u - r, 0) : u + r + 1]
        near = static[window]
        expected[v, u] = gray[window][near].mean() if near.any() else mean
    assert np.array_equal(out[static], gray[static])
    assert np.abs(out.astype(np.float64) - expected).max() <= 0.5 + 1e-9
    assert np.array_equal(out, np.rint(expected).astype(np.uint8))


def test_features_of_a_halved_image_are_those_of_the_image_itself(pair):
    """``first_level=1`` on an image blown up 2x (each pixel a 2x2 block, which
    INTER_AREA halves back exactly) gives the features of the original image, at the
    big image's pixel coordinates (``u = 2 (u' + 0.5) - 0.5``) and points."""
    cam, a, _ = pair
    mask = np.zeros(a.depth_m.shape, bool)
    mask[100:300, 200:350] = True

    def big(img: np.ndarray) -> np.ndarray:
        return np.repeat(np.repeat(img, 2, axis=0), 2, axis=1)

    big_cam = replace(
        cam,
        width=2 * cam.width,
        height=2 * cam.height,
        fx=2 * cam.fx,
        fy=2 * cam.fy,
        cx=2 * (cam.cx + 0.5) - 0.5,
        cy=2 * (cam.cy + 0.5) - 0.5,
    )
    small = FeatureExtractor(cam, FeatureConfig(mask_dilate_px=4))
    halved = FeatureExtractor(big_cam, FeatureConfig(mask_dilate_px=8, first_level=1))
    f = small.extract(a.color_rgb, a.depth_m, mask)
    g = halved.extract(big(a.color_rgb), big(a.depth_m), big(mask))
    assert len(f) > 500
    assert np.array_equal(g.descriptors, f.descriptors)
    assert np.allclose(g.keypoints_px, 2 * (f.keypoints_px + 0.5) - 0.5, atol=1e-4)
    # The same points where both read the depth of the same original pixel.
    same = np.all(np.rint(g.keypoints_px) // 2 == np.rint(f.keypoints_px), axis=1)
    assert same.mean() > 0.5
    assert np.array_equal(g.has_depth[same], f.has_depth[same])
    assert np.allclose(g.points_cam[same], f.points_cam[same], atol=1e-5)
