"""The hybrid front-end on two real TUM frames with motion-capture poses."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.config import TrackingConfig
from nidtools.datasets import open_sequence
from nidtools.geometry import invert_pose, rotation_angle_deg, se3_exp
from nidtools.slam.frontends.hybrid import HybridFrontend
from nidtools.slam.keyframes import Keyframe


def _gap(T_a, T_b) -> tuple[float, float]:
    d = invert_pose(T_a) @ T_b
    return float(np.linalg.norm(d[:3, 3])), float(rotation_angle_deg(d[None, :3, :3])[0])


@pytest.fixture
def tracked(fr1_xyz):
    """Frame 6 of fr1/xyz tracked against frame 0 (the keyframe) from a guess
    ``offset`` (a twist) off the truth; returns the result, the starts aligned from
    and the true pose."""
    seq = open_sequence(fr1_xyz)
    a, b = seq[0], seq[6]
    none = np.zeros(a.depth_m.shape, bool)

    def run(offset: np.ndarray):
        fe = HybridFrontend(seq.camera, TrackingConfig())
        fe.add_keyframe(0, Keyframe(0, 0.0, a.color_rgb, a.depth_m, a.T_world_cam))
        starts: list[np.ndarray] = []
        align = fe._align

        def recorded(view, k, T_ref_cur, *args, **kwargs):
            starts.append(a.T_world_cam @ T_ref_cur)
            return align(view, k, T_ref_cur, *args, **kwargs)

        fe._align = recorded  # type: ignore[method-assign]
        view = fe.view(b.color_rgb, b.depth_m, none)
        return fe.track(view, 0, a.T_world_cam, b.T_world_cam @ se3_exp(offset)), starts

    return run, b.T_world_cam


def test_features_that_agree_with_the_guess_start_no_second_alignment(tracked):
    run, T_true = tracked
    res, starts = run(np.zeros(6))
    assert len(starts) == 1 and res.start == "motion"
    assert res.feature_inliers > 100
    gap_m, gap_deg = _gap(T_true, res.T_world_cam)
    assert gap_m < 0.01 and gap_deg < 0.5


@pytest.mark.parametrize("offset", [[0.05, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0.05, 0]])
def test_a_guess_far_off_adds_the_features_pose_as_a_second_start(tracked, offset):
    """5 cm or 2.9 degrees off: the PnP pose, found without the guess, starts a second
    alignment, and the track ends within a centimetre of the motion capture's."""
    run, T_true = tracked
    res, starts = run(np.array(offset, dtype=float))
    assert len(starts) == 2
    assert _gap(T_true, starts[1])[0] < 0.015  # the features' pose, near the truth
    gap_m, gap_deg = _gap(T_true, res.T_world_cam)
    assert gap_m < 0.01 and gap_deg < 0.5
    assert res.T_ref_cur_features is not None
