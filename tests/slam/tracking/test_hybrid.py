"""The hybrid front-end on two real TUM frames with motion-capture poses."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.config import TrackingConfig
from nidtools.datasets import open_sequence
from nidtools.geometry import invert_pose, rotation_angle_deg, se3_exp
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.tracking.frontends.hybrid import HybridFrontend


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


@pytest.fixture
def pair(fr1_xyz):
    """fr1/xyz frames 0 (the keyframe) and 6 in a hybrid front-end, and their poses."""
    seq = open_sequence(fr1_xyz)
    a, b = seq[0], seq[6]
    fe = HybridFrontend(seq.camera, TrackingConfig())
    fe.add_keyframe(0, Keyframe(0, 0.0, a.color_rgb, a.depth_m, a.T_world_cam))
    view = fe.view(b.color_rgb, b.depth_m, np.zeros(a.depth_m.shape, bool))
    return fe, view, a.T_world_cam, b.T_world_cam


def _stuck(fe, monkeypatch, T_world_ref, where: dict[str, np.ndarray], share: dict[str, float]):
    """Make every dense alignment settle at ``where[start]`` (a world pose) with match
    share ``share[start]``, by the start it is given (``motion`` or ``features``)."""
    align = fe._align

    def settled(view, k, T_ref_cur, anchors=None, wide=False):
        res = align(view, k, T_ref_cur, anchors, wide)
        name = "features" if len(settled.calls) else "motion"
        settled.calls.append(name)
        res.T_ref_cur = invert_pose(T_world_ref) @ where[name]
        res.inlier_share = share[name]
        return res

    settled.calls = []
    monkeypatch.setattr(fe, "_align", settled)
    return settled.calls


def test_the_start_that_matches_more_of_the_frame_wins(pair, monkeypatch):
    """Two starts (the guess 5 cm off): each alignment's end is made up, and the one
    with the larger match share is the track, whichever start it came from. Broken by
    keeping the first start's (or the last's): one of the two cases fails."""
    fe, view, T_ref, T_true = pair
    guess = T_true @ se3_exp(np.array([0.05, 0, 0, 0, 0, 0]))
    near = T_true @ se3_exp(np.array([0.004, 0, 0, 0, 0, 0]))
    for winner, shares in (("motion", (0.8, 0.7)), ("features", (0.7, 0.8))):
        where = {"motion": near if winner == "motion" else guess}
        where["features"] = near if winner == "features" else guess
        share = {"motion": shares[0], "features": shares[1]}
        calls = _stuck(fe, monkeypatch, T_ref, where, share)
        res = fe.track(view, 0, T_ref, guess)
        assert calls == ["motion", "features"]
        assert res.start == winner and _gap(near, res.T_world_cam)[0] < 1e-6
        monkeypatch.undo()


def test_a_strong_feature_pose_the_dense_terms_will_not_reach_is_the_pose_placed(pair, monkeypatch):
    """Both dense alignments settle 15 cm from where 100+ PnP inliers agree the camera
    is (a sensor whose depth and colour disagree): the features' pose is the track, not
    only its reason string. Broken by keeping the dense result: 15 cm off."""
    fe, view, T_ref, T_true = pair
    off = T_true @ se3_exp(np.array([0.15, 0, 0, 0, 0, 0]))
    _stuck(
        fe, monkeypatch, T_ref, {"motion": off, "features": off}, {"motion": 0.9, "features": 0.9}
    )
    res = fe.track(view, 0, T_ref, T_true @ se3_exp(np.array([0.05, 0, 0, 0, 0, 0])))
    assert res.start == "features only" and res.feature_inliers >= 100
    np.testing.assert_allclose(res.T_ref_cur, res.T_ref_cur_features, atol=1e-12)
    np.testing.assert_allclose(res.T_world_cam, T_ref @ res.T_ref_cur_features, atol=1e-12)
    gap_m, gap_deg = _gap(T_true, res.T_world_cam)
    assert gap_m < 0.015 and gap_deg < 0.5  # the features' pose: the motion capture's
