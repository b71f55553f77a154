"""When a tracked frame is not trusted: each check of nidtools.slam.tracking.lost on a
known case."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.config import TrackingConfig
from nidtools.geometry import so3_exp
from nidtools.slam.tracking.frontends.base import TrackResult
from nidtools.slam.tracking.lost import lost_reason

CFG = TrackingConfig()


def _pose(x_m: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = so3_exp(np.array([0.0, np.radians(yaw_deg), 0.0]))
    T[0, 3] = x_m
    return T


def _track(T, overlap=0.8, features=None, inliers=0) -> TrackResult:
    return TrackResult(T, T, overlap, T_ref_cur_features=features, feature_inliers=inliers)


def test_a_plausible_frame_is_trusted():
    assert lost_reason(_track(_pose(0.02, 2.0)), np.eye(4), 1 / 30, CFG) == ""


@pytest.mark.parametrize(
    "T, dt, why",
    [
        (_pose(0.45), 1 / 30, "jump (13.5 m/s)"),  # the Bonn crowd's jump
        (_pose(0.45), 0.2, ""),  # the same step over six frames' time is a walk
        (_pose(0, 15.0), 1 / 30, "turn (450 deg/s)"),
        (_pose(0, 15.0), None, "turn (450 deg/s)"),  # no timestamps: 30 Hz assumed
    ],
)
def test_motion_no_camera_makes_is_a_jump(T, dt, why):
    assert lost_reason(_track(T), np.eye(4), dt, CFG) == why


def test_too_little_static_overlap_is_not_trusted():
    assert lost_reason(_track(np.eye(4), overlap=0.1), None, None, CFG) == "overlap 0.10"


def test_a_strong_feature_pose_elsewhere_marks_the_track_lost():
    """Strong features (twice ``min_inliers``) 20 cm off the track make it lost; one
    inlier fewer does not. (That the feature pose is then the one placed:
    ``test_hybrid``'s ``..._is_the_pose_placed``.) Broken by ignoring the feature pose
    in ``lost_reason``: the first case is trusted."""
    strong = 2 * CFG.features.min_inliers
    far = _pose(0.2)
    assert lost_reason(_track(np.eye(4), features=far, inliers=strong), None, None, CFG) == (
        "features disagree (20 cm, 0.0 deg)"
    )
    weak = _track(np.eye(4), features=far, inliers=strong - 1)
    assert lost_reason(weak, None, None, CFG) == ""


def test_the_checks_can_be_turned_off():
    off = TrackingConfig()
    off.lost.enabled = False
    assert lost_reason(_track(_pose(5.0), overlap=0.0), np.eye(4), 1 / 30, off) == ""
    bad = np.full((4, 4), np.nan)
    assert lost_reason(_track(bad), np.eye(4), 1 / 30, CFG) == "diverged"


def test_the_overlap_check_reads_support_not_the_raw_overlap():
    """``support`` (the share without the keyframe's depth edges) decides, not R_o: a
    small image matches little of itself by R_o and still holds. Broken by reading
    ``overlap`` in ``lost_reason``: the first case is lost at 0.10."""
    held = TrackResult(np.eye(4), np.eye(4), overlap=0.10, support=0.6)
    assert lost_reason(held, None, None, CFG) == ""
    thin = TrackResult(np.eye(4), np.eye(4), overlap=0.8, support=0.1)
    assert lost_reason(thin, None, None, CFG) == "overlap 0.10"
    unknown = TrackResult(np.eye(4), np.eye(4), overlap=0.1)  # support NaN: R_o decides
    assert lost_reason(unknown, None, None, CFG) == "overlap 0.10"


def test_a_strong_feature_pose_turned_away_is_a_disagreement_too():
    """The feature check's rotation threshold (``max_feature_gap_deg``, 5 deg) on its
    own: the same position, turned 6 deg, is lost; 4 deg is not. Broken by checking the
    translation gap alone: the first case passes."""
    strong = 2 * CFG.features.min_inliers
    turned = _track(np.eye(4), features=_pose(0.0, 6.0), inliers=strong)
    assert lost_reason(turned, None, None, CFG) == "features disagree (0 cm, 6.0 deg)"
    near = _track(np.eye(4), features=_pose(0.0, 4.0), inliers=strong)
    assert lost_reason(near, None, None, CFG) == ""
