"""Dense RGB-D alignment recovers a known motion between two rendered views."""

from dataclasses import replace

import numpy as np
import pytest

from nidtools.camera import PinholeCamera
from nidtools.config import SynthConfig, TrackingConfig, resolve_config
from nidtools.geometry import invert_pose, se3_exp, so3_log
from nidtools.slam.alignment.odometry import AlignConfig, align
from nidtools.slam.alignment.pyramid import build_pyramid
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.tracking.frontends.dense import DenseFrontend
from nidtools.synth.render import Renderer
from nidtools.synth.scene import build_scene, camera_path
from nidtools.synth.sensor import exact_depth, kinect_depth

CAM = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)

EXACT = TrackingConfig(depth_noise=0.0)
"""Exact rendered depth has no sensor noise: its points weigh alike at any range."""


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
    res = align(ref, cur, np.eye(4), AlignConfig.from_tracking(EXACT))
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


@pytest.mark.parametrize("first_level", [0, 2])
def test_support_leaves_out_depth_edges_only(renderer, first_level):
    """A frame against itself: every pixel with a normal matches and the pixels without
    one (depth edges) are left out, so support is nearly 1 at any resolution (only the
    last row and column, which the bilinear lookup cannot reach, count against it),
    while the inlier share (of all valid pixels) falls as the image shrinks."""
    T0 = camera_path(SynthConfig(seed=1), np.array([1.0]))[0]
    c, d = _view(renderer, T0)
    pyr = build_pyramid(c, d, CAM, 3, first_level=first_level)
    res = align(pyr, pyr, np.eye(4), None)
    fine = pyr[0]
    with_normal = (np.abs(fine.normal).sum(-1) > 0) & (fine.depth_m > 0)
    valid = fine.depth_m > 0
    reachable = np.zeros_like(valid)
    reachable[:-1, :-1] = True
    edges = valid & ~with_normal & reachable
    # (within 2 points: the alignment subsamples the pixels of the largest level)
    assert res.support == pytest.approx(with_normal.sum() / (valid.sum() - edges.sum()), abs=0.02)
    assert res.support > 0.85
    assert res.inlier_share == pytest.approx(with_normal.sum() / valid.sum(), abs=0.02)
    assert res.inlier_share < 0.95
    # Turned 20 deg and only measured (one step at the finest level, as the front-end's
    # overlap probe does): what falls outside the reference counts as unmatched.
    probe = replace(AlignConfig.from_tracking(resolve_config().slam.tracking), iterations=(0, 0, 1))
    c1, d1 = _view(renderer, T0 @ se3_exp(np.array([0.0, 0.0, 0.0, 0.0, 0.35, 0.0])))
    cur = build_pyramid(c1, d1, CAM, 3, first_level=first_level)
    assert align(pyr, cur, np.eye(4), probe).support < 0.7


@pytest.mark.parametrize("first_level", [0, 1])
def test_a_pyramid_under_a_larger_mask_reuses_the_intensities_exactly(renderer, first_level):
    """A view rebuilt for a larger mask (motion masks) takes the earlier view's
    intensities and gradients: the same arrays a fresh build makes, depth redone."""
    T0 = camera_path(SynthConfig(seed=1), np.array([0.7]))[0]
    c, d = _view(renderer, T0)
    d = d.astype(np.float32)
    mask = np.zeros(d.shape, bool)
    mask[30:70, 40:90] = True
    first = build_pyramid(c, d, CAM, 3, first_level)
    masked = np.where(mask, np.float32(0), d)
    fresh = build_pyramid(c, masked, CAM, 3, first_level, mask)
    reused = build_pyramid(c, masked, CAM, 3, first_level, mask, same_color=first)
    for a, b, old in zip(fresh, reused, first, strict=True):
        assert b.gray is old.gray and b.grad_x is old.grad_x  # not recomputed
        for name in ("depth_m", "gray", "grad_x", "grad_y", "vertex", "normal", "dynamic"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert (a.fx, a.fy, a.cx, a.cy) == (b.fx, b.fy, b.cx, b.cy)
    assert not np.array_equal(fresh[0].depth_m, first[0].depth_m)
    with pytest.raises(ValueError, match="levels"):
        build_pyramid(c, masked, CAM, 2, first_level, mask, same_color=first)


def _frontend_pair(renderer, yaw_deg: float):
    """The dense front-end (160x120 from the finest level) with keyframe 0 at T0, and
    the view of a frame turned ``yaw_deg`` about its y axis (2 cm forward)."""
    cfg = replace(EXACT, first_level=0)
    fe = DenseFrontend(CAM, cfg)
    T0 = camera_path(SynthConfig(seed=1), np.array([0.5]))[0]
    motion = np.array([0.0, 0.0, 0.02, 0.0, np.radians(yaw_deg), 0.0])
    c0, d0 = _view(renderer, T0)
    c1, d1 = _view(renderer, T0 @ se3_exp(motion))
    none = np.zeros(d0.shape, dtype=bool)
    fe.add_keyframe(0, Keyframe(0, 0.0, c0, d0, T0), fe.view(c0, d0, none))
    return fe, T0, T0 @ se3_exp(motion), fe.view(c1, d1, none)


def test_the_configured_levels_align_as_a_pyramid_of_only_them(renderer):
    """Every pyramid carries the wide levels, but a frame that comes on time is aligned
    on the configured ones alone, exactly as before they existed (offline runs stay the
    same bit for bit)."""
    fe, T0, T1, view = _frontend_pair(renderer, 5.0)
    cfg = fe.cfg
    assert len(view.parts["pyramid"]) == cfg.pyramid_levels + cfg.wide_levels == 4
    got = fe.track(view, 0, T0, T0)
    c0, d0 = _view(renderer, T0)
    c1, d1 = _view(renderer, T1)
    ref = build_pyramid(c0, d0, CAM, cfg.pyramid_levels, 0, np.zeros(d0.shape, bool))
    cur = build_pyramid(c1, d1, CAM, cfg.pyramid_levels, 0, np.zeros(d1.shape, bool))
    want = align(ref, cur, invert_pose(T0) @ T0, AlignConfig.from_tracking(cfg))
    np.testing.assert_array_equal(got.T_world_cam, DenseFrontend._result(want, T0, T0).T_world_cam)


@pytest.mark.parametrize("yaw_deg", [9.0, 12.0])
def test_a_wide_alignment_catches_a_turn_the_configured_levels_miss(renderer, yaw_deg):
    """A turn the guess misses by 9-12 deg (frames dropped in a fast turn): the three
    configured levels settle 40-70 cm off, trading the turn for a translation (as the
    realtime runs' wrong tracks did); with the coarser level first, within 2 mm."""
    fe, T0, T1, view = _frontend_pair(renderer, yaw_deg)
    for wide, worst_m in ((False, 0.3), (True, None)):
        err = invert_pose(T1) @ fe.track(view, 0, T0, T0, wide=wide).T_world_cam
        gap_m = float(np.linalg.norm(err[:3, 3]))
        if worst_m is not None:
            assert gap_m > worst_m
        else:
            assert gap_m < 0.002
            assert np.rad2deg(np.linalg.norm(so3_log(err[:3, :3]))) < 0.1


def _noisy_view(renderer, T, gain, seed):
    out = renderer.render(T, 0.0)
    color = (np.clip(out.color * gain, 0, 1) * 255).astype(np.uint8)
    rng = np.random.default_rng(seed)
    return color, kinect_depth(out.depth_m, out.cos_incidence, rng)


@pytest.mark.parametrize("gain", [0.8, 1.25])
def test_an_exposure_change_is_fitted_not_taken_for_motion(renderer, gain):
    """The Bonn sensor's failure, reproduced: its auto-exposure moves the static
    background's brightness by up to 40% between frames, and unfitted the photometric
    terms turn the camera to explain it (dense pairs over-rotated 1.2x there, 1 deg of
    error at 10 frames apart). With ``photo_gain`` the alignment finds the gain and the
    pose. Broken by fitting no gain (``_align_level`` ignoring ``fit_gain``): 1.1-1.9 cm,
    0.2-0.4 deg."""
    T0 = camera_path(SynthConfig(seed=1), np.array([2.0]))[0]
    motion = se3_exp(np.array([0.02, -0.01, 0.015, 0.01, -0.04, 0.02]))
    c0, d0 = _noisy_view(renderer, T0, 1.0, 0)
    c1, d1 = _noisy_view(renderer, T0 @ motion, gain, 1)
    ref = build_pyramid(c0, d0, CAM, 3, first_level=0)
    cur = build_pyramid(c1, d1, CAM, 3, first_level=0)
    cfg = AlignConfig.from_tracking(TrackingConfig(photo_gain=True))  # the bonn preset's
    res = align(ref, cur, np.eye(4), cfg)
    err = invert_pose(motion) @ res.T_ref_cur
    assert res.gain == pytest.approx(1 / gain, rel=0.02)
    assert np.linalg.norm(err[:3, 3]) < 0.005
    assert np.rad2deg(np.linalg.norm(so3_log(err[:3, :3]))) < 0.1
