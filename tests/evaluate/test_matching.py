"""Pairing poses: evo's nearest-timestamp rule reproduced exactly, and pairing by index."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nidtools.association import associate_greedy, associate_nearest_evo
from nidtools.errors import EvaluationError
from nidtools.evaluate.matching import match_by_index, match_by_time


def _evo_pairs(ref_s, est_s, max_diff, offset):
    """Stamps of the pairs evo's associate_trajectories makes (identity poses)."""
    from evo.core import sync
    from evo.core.trajectory import PoseTrajectory3D

    def traj(stamps):
        n = len(stamps)
        return PoseTrajectory3D(
            positions_xyz=np.zeros((n, 3)),
            orientations_quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)),
            timestamps=np.array(stamps),
        )

    try:
        r, e = sync.associate_trajectories(
            traj(ref_s), traj(est_s), max_diff=max_diff, offset_2=offset
        )
    except sync.SyncException:
        return np.zeros(0), np.zeros(0)
    return r.timestamps, e.timestamps


stamps = st.lists(
    st.floats(0, 5, allow_nan=False).map(lambda x: round(x, 2)), min_size=1, max_size=40
).map(lambda xs: np.sort(np.asarray(xs)))


@settings(max_examples=150, deadline=None)
@given(
    ref=stamps,
    est=stamps,
    max_diff=st.sampled_from([0.0, 0.01, 0.02, 0.05, 0.3]),
    offset=st.sampled_from([0.0, 0.01, -0.02, 0.1]),
)
def test_same_pairs_as_evo(ref, est, max_diff, offset):
    """Any stamps (ties, repeats, either one longer, offsets): evo's pairs, in evo's order."""
    idx_ref, idx_est = associate_nearest_evo(ref, est, max_diff, offset)
    evo_ref, evo_est = _evo_pairs(ref, est, max_diff, offset)
    np.testing.assert_array_equal(ref[idx_ref], evo_ref)
    np.testing.assert_array_equal(est[idx_est], evo_est)


def test_rule_details():
    # Inclusive tolerance (TUM's associate.py is exclusive); the earlier stamp on a tie.
    ref = np.array([0.0, 1.0, 2.0])
    ia, ib = associate_nearest_evo(ref, np.array([0.5, 2.6]), 0.5)
    assert ia.tolist() == [0] and ib.tolist() == [0]
    assert len(associate_greedy(ref, np.array([0.5]), 0.5)[0]) == 0
    # The shorter trajectory drives, so matches need not be one-to-one.
    ia, ib = associate_nearest_evo(np.array([0.0, 0.01]), np.array([0.005]), 0.02)
    assert (ia.tolist(), ib.tolist()) == ([0], [0])
    ia, ib = associate_nearest_evo(np.array([0.0]), np.array([-0.01, 0.005, 0.01]), 0.02)
    assert (ia.tolist(), ib.tolist()) == ([0], [1])
    ia, ib = associate_nearest_evo(np.array([0.0, 0.004]), np.array([0.001, 0.002, 0.003]), 0.02)
    assert (ia.tolist(), ib.tolist()) == ([0, 1], [0, 2])


def test_counts_and_ratio():
    gt = np.arange(0, 10, 0.01)
    est = np.concatenate([np.arange(-2, 0, 1 / 30), np.arange(0, 10, 1 / 30)])  # 60 before gt
    m = match_by_time(est, gt, 0.02)
    assert m.n_est == len(est) and m.n_gt == len(gt)
    assert m.matched == 300  # the last stamp before the ground truth is 0.033 s away
    assert m.unmatched_estimate == len(est) - m.matched
    assert m.match_ratio == pytest.approx(m.matched / len(est))
    assert m.max_abs_dt_s <= 0.02
    d = m.to_dict()
    assert d["matched"] == 300 and d["unmatched_estimate"] == 60 and d["mode"] == "time"


def test_no_match_says_how_far_and_why():
    gt = np.arange(100.0, 110.0, 0.01)
    with pytest.raises(EvaluationError, match=r"within 0.02 s.*nearest 0.31 s"):
        match_by_time(np.array([110.3, 111.0]), gt, 0.02, est_name="est.txt")
    # A wrong time base shows in the spans.
    with pytest.raises(EvaluationError, match=r"estimate stamps 0.000\.\.1\.000 s.*100\.000"):
        match_by_time(np.array([0.0, 1.0]), gt, 0.02)


def test_pairing_by_order_is_offered_only_where_it_means_something():
    """Two clock-time spans apart are two recordings: --match index would give numbers
    against the wrong sequence, so it is not offered there."""
    other = np.arange(1305031229.0, 1305031239.0, 0.03)  # a TUM recording's Unix seconds
    this = np.arange(1311868164.0, 1311868170.0, 0.03)  # another's, weeks later
    with pytest.raises(EvaluationError, match="never overlap") as exc:
        match_by_time(this, other, 0.02)
    assert "--match index" not in str(exc.value)
    with pytest.raises(EvaluationError, match="--match index"):
        match_by_time(np.arange(0.0, 6.0, 0.03), other, 0.02)  # seconds from the start
    with pytest.raises(EvaluationError, match="--offset or --max-diff") as exc:
        match_by_time(other[::5] + 0.015, other[1::5] + 0.012, 0.001)  # overlapping clocks
    assert "--match index" not in str(exc.value)


def test_by_index_warns_on_length_mismatch(caplog):
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        m = match_by_index(5, 7, "est.txt")
    assert m.matched == 5 and m.unmatched_gt == 2 and m.mode == "index"
    assert "est.txt has 5 poses, the ground truth 7" in caplog.text


def test_tum_and_evo_rules_agree_on_real_frame_rates(fr1_rpy):
    """30 Hz camera frames against 100 Hz motion capture: the two rules make the same pairs."""
    from nidtools.trajectory import read_tum_trajectory

    rgb = np.loadtxt(fr1_rpy / "rgb.txt", usecols=0, comments="#")
    gt = read_tum_trajectory(fr1_rpy / "groundtruth.txt").timestamps_s
    evo_gt, evo_rgb = associate_nearest_evo(gt, rgb, 0.02)
    tum_rgb, tum_gt = associate_greedy(rgb, gt, 0.02)
    assert len(evo_rgb) > 150
    np.testing.assert_array_equal(evo_rgb, tum_rgb)
    np.testing.assert_array_equal(evo_gt, tum_gt)
