"""PinholeCamera.sees: the one "is this point seen" rule, on known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.camera import DepthViews, PinholeCamera, kinect_focal_px

CAM = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)


def test_points_in_front_inside_the_image_and_not_behind_the_surface_are_seen():
    T = np.eye(4)
    pts = np.array(
        [
            [0.0, 0.0, 2.0],  # on the optical axis
            [0.0, 0.0, -2.0],  # behind the camera
            [0.0, 0.0, 0.01],  # nearer than near_m
            [10.0, 0.0, 2.0],  # outside the image
            [0.0, 0.0, 3.0],  # behind the measured wall at 2 m
        ]
    )
    assert CAM.sees(pts, T).tolist() == [True, False, False, False, True]
    wall = np.full((48, 64), 2.0, np.float32)
    assert CAM.sees(pts, T, wall, margin_m=0.1).tolist() == [True, False, False, False, False]
    assert CAM.sees(pts, T, wall, margin_m=1.5)[4]
    assert not CAM.sees(pts, T, np.zeros_like(wall))[0]  # nothing measured there
    assert not CAM.sees(pts, T, far_m=1.5)[0]
    # A depth map at a stride: pixel (u, v) is depth[v / s, u / s].
    assert CAM.sees(pts, T, wall[::4, ::4], depth_stride=4, margin_m=0.1)[0]


def test_many_poses_at_once_equal_one_at_a_time():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-2, 2, (500, 3)) + [0, 0, 2]
    poses = np.repeat(np.eye(4)[None], 5, axis=0)
    poses[:, :3, 3] = rng.uniform(-0.5, 0.5, (5, 3))
    batch = CAM.sees(pts, poses)
    for i, T in enumerate(poses):
        np.testing.assert_array_equal(batch[i], CAM.sees(pts, T))
    with pytest.raises(ValueError):
        CAM.sees(pts, poses, np.ones((48, 64)))


def test_the_kinect_focal_rule_scales_with_width():
    assert kinect_focal_px(640) == 525.0 and kinect_focal_px(320) == 262.5


def _sees_ref(camera, pts, T, depth_m, depth_stride, margin_m, far_m):
    """The rule as whole-array numpy passes (before the depth test was one loop)."""
    p = (pts - T[:3, 3]) @ T[:3, :3]
    u, v, ok = camera.project(p, min_depth_m=0.05)
    if far_m is not None:
        ok &= p[:, 2] < far_m
    ok &= (u >= -0.5) & (u < camera.width - 0.5) & (v >= -0.5) & (v < camera.height - 0.5)
    h, w = depth_m.shape
    ui = np.clip(np.rint(u / depth_stride).astype(np.int64), 0, w - 1)
    vi = np.clip(np.rint(v / depth_stride).astype(np.int64), 0, h - 1)
    measured = depth_m[vi, ui].astype(np.float32)
    return ok & (measured > 0) & (p[:, 2] <= measured + margin_m)


@pytest.mark.parametrize(("stride", "dtype"), [(1, np.float32), (4, np.float16)])
@pytest.mark.parametrize("far_m", [None, 3.0])
def test_the_depth_test_matches_the_numpy_reference(stride, dtype, far_m):
    from nidtools.geometry import se3_exp

    rng = np.random.default_rng(stride)
    for _ in range(20):
        T = se3_exp(rng.normal(size=6) * 0.3)
        pts = rng.normal(size=(2000, 3)) * 2 + np.array([0.0, 0.0, 2.0])
        depth = (rng.random((48 // stride, 64 // stride)) * 4).astype(dtype)
        depth[rng.random(depth.shape) < 0.2] = 0
        got = CAM.sees(pts, T, depth, depth_stride=stride, margin_m=0.1, far_m=far_m)
        want = _sees_ref(CAM, pts, T, depth, stride, 0.1, far_m)
        assert 10 < want.sum() < 1000  # some seen, most not
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(("stride", "far_m"), [(1, None), (4, 3.0)])
def test_shares_of_many_views_equal_the_one_view_rule(stride, far_m):
    from nidtools.geometry import se3_exp

    rng = np.random.default_rng(7)
    views = DepthViews()
    depths, poses = [], []
    for _ in range(40):
        depth = (rng.random((48 // stride, 64 // stride)) * 4).astype(np.float32)
        depth[rng.random(depth.shape) < 0.2] = 0
        depths.append(depth[:, ::-1])  # not C-contiguous: kept as a contiguous copy
        views.append(depths[-1])
        poses.append(se3_exp(rng.normal(size=6) * 0.3))
    pts = rng.normal(size=(400, 3)) * 2 + np.array([0.0, 0.0, 2.0])
    got = CAM.seen_shares(
        pts, np.stack(poses), views, depth_stride=stride, margin_m=0.1, far_m=far_m
    )
    want = [
        CAM.sees(pts, T, d, depth_stride=stride, margin_m=0.1, far_m=far_m).mean()
        for T, d in zip(poses, depths, strict=True)
    ]
    assert 0 < min(want) and max(want) < 1
    np.testing.assert_array_equal(got, want)
    # The first K views only; no points: nothing seen; more poses than views: refused.
    np.testing.assert_array_equal(
        CAM.seen_shares(pts, np.stack(poses[:3]), views, depth_stride=stride, margin_m=0.1,
                        far_m=far_m), want[:3],
    )  # fmt: skip
    assert CAM.seen_shares(np.zeros((0, 3)), np.stack(poses), views).tolist() == [0.0] * 40
    with pytest.raises(ValueError, match="41 poses but 40 depths"):
        CAM.seen_shares(pts, np.stack([*poses, poses[0]]), views)


def test_depth_views_refuse_a_depth_of_another_size():
    views = DepthViews()
    views.append(np.ones((48, 64), np.float64))  # any dtype: kept as float32
    assert len(views) == 1 and views.shape == (48, 64)
    with pytest.raises(ValueError, match="shape"):
        views.append(np.ones((24, 32), np.float32))
