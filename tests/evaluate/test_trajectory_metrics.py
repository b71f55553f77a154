"""ATE and RPE on trajectories with a known answer, RPE per second, and bad settings."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from nidtools.config import EvaluateConfig
from nidtools.errors import ConfigError, EvaluationError
from nidtools.evaluate import evaluate_trajectory
from nidtools.evaluate.trajectory_metrics import (
    ErrorStats,
    relative_errors,
    rotation_angle_deg,
    rpe_pairs,
)
from nidtools.geometry import pose_from_quat_xyzw
from nidtools.trajectory import Trajectory


def _helix(n: int = 300, rate_hz: float = 30.0, t0: float = 1000.0) -> Trajectory:
    """A camera on a rising helix, turning as it goes, at exact stamps."""
    t = np.arange(n) / rate_hz
    xyz = np.stack([np.cos(0.5 * t), np.sin(0.5 * t), 0.1 * t], axis=1)
    rot = Rotation.from_euler("zyx", np.stack([0.5 * t, 0.2 * np.sin(t), 0.1 * t], 1))
    return Trajectory(t0 + t, pose_from_quat_xyzw(xyz, rot.as_quat()))


def _run(est: Trajectory, gt: Trajectory, **cfg):
    return evaluate_trajectory(est, gt, EvaluateConfig(**cfg), "est")


def _moved(traj: Trajectory, G: np.ndarray, scale: float = 1.0) -> Trajectory:
    T = traj.T_world_cam.copy()
    T[:, :3, :3] = G[:3, :3] @ T[:, :3, :3]
    T[:, :3, 3] = scale * T[:, :3, 3] @ G[:3, :3].T + G[:3, 3]
    return Trajectory(traj.timestamps_s.copy(), T)


G = pose_from_quat_xyzw(
    np.array([3.0, -2.0, 0.5]), Rotation.from_rotvec([0.3, -1.2, 2.0]).as_quat()
)


def test_rigid_copy_has_zero_error_with_se3():
    gt = _helix()
    r = _run(_moved(gt, G), gt)
    assert r.ate_trans_m.rmse < 1e-9 and r.ate_trans_m.max < 1e-9
    assert r.ate_rot_deg.max < 1e-6
    assert r.rpe.trans_m.max < 1e-9 and r.rpe.rot_deg.max < 1e-6
    assert r.matches.matched == len(gt) and r.matches.match_ratio == 1.0
    np.testing.assert_allclose(r.alignment.matrix, np.linalg.inv(G), atol=1e-9)
    unaligned = _run(_moved(gt, G), gt, align="none")
    assert unaligned.ate_trans_m.rmse > 1.0
    assert unaligned.rpe.trans_m.max < 1e-9  # RPE does not see the change of world frame


def test_constant_offset_gives_the_offset():
    gt = _helix()
    c = np.array([0.03, -0.04, 0.0])  # 5 cm, in each camera's own frame
    T = gt.T_world_cam.copy()
    T[:, :3, 3] += (T[:, :3, :3] @ c[:, None])[:, :, 0]
    r = _run(Trajectory(gt.timestamps_s, T), gt, align="none")
    for v in (r.ate_trans_m.rmse, r.ate_trans_m.mean, r.ate_trans_m.median, r.ate_trans_m.min):
        assert v == pytest.approx(0.05, abs=1e-12)
    assert r.ate_trans_m.std == pytest.approx(0.0, abs=1e-12)
    # A constant world-frame shift is taken out by any alignment.
    shifted = Trajectory(gt.timestamps_s, gt.T_world_cam.copy())
    shifted.T_world_cam[:, :3, 3] += c
    assert _run(shifted, gt, align="none").ate_trans_m.mean == pytest.approx(0.05)
    for mode in ("se3", "origin"):
        assert _run(shifted, gt, align=mode).ate_trans_m.max < 1e-9


def test_constant_rotation_offset_gives_the_angle():
    gt = _helix()
    T = gt.T_world_cam.copy()
    T[:, :3, :3] = T[:, :3, :3] @ Rotation.from_rotvec([0, np.deg2rad(3.0), 0]).as_matrix()
    r = _run(Trajectory(gt.timestamps_s, T), gt)  # positions unchanged: identity alignment
    assert r.ate_trans_m.max < 1e-9
    assert r.ate_rot_deg.min == pytest.approx(3.0, abs=1e-9)
    assert r.ate_rot_deg.max == pytest.approx(3.0, abs=1e-9)


def test_scaled_copy_is_recovered_by_sim3_only():
    gt = _helix()
    est = _moved(gt, G, scale=0.25)  # a monocular estimate: another frame and scale
    r = _run(est, gt, align="sim3")
    assert r.alignment.scale == pytest.approx(4.0, rel=1e-9)
    assert r.ate_trans_m.max < 1e-9 and r.rpe.trans_m.max < 1e-9
    assert _run(est, gt, align="se3").ate_trans_m.rmse > 0.1


def test_rpe_in_frames_counts_matched_poses():
    gt = _helix(100)
    r = _run(gt, gt, delta=10)
    assert r.rpe.pairs == 9  # (0, 10) ... (80, 90): consecutive
    assert _run(gt, gt, delta=10, pairs="all").rpe.pairs == 90


def test_rpe_per_second_of_a_constant_drift():
    """Positions drifting at v m/s: the RPE over 1 s is |v|, exactly."""
    gt = _helix(300)
    v = np.array([0.02, 0.0, -0.015])  # 2.5 cm/s
    T = gt.T_world_cam.copy()
    T[:, :3, 3] += v * (gt.timestamps_s - gt.timestamps_s[0])[:, None]
    est = Trajectory(gt.timestamps_s, T)
    r = _run(est, gt, align="none", delta=1, delta_unit="s")
    assert r.rpe.pairs == 300 - 30 - 1  # every pose starts a pair; none ends at the last
    assert r.rpe.trans_m.min == pytest.approx(0.025, abs=1e-9)
    assert r.rpe.trans_m.max == pytest.approx(0.025, abs=1e-9)
    c = _run(est, gt, align="none", delta=1, delta_unit="s", pairs="consecutive")
    assert c.rpe.pairs == 9 and c.rpe.trans_m.rmse == pytest.approx(0.025, abs=1e-9)


def _tum_rule_pairs(stamps, delta):
    """The TUM evaluate_rpe.py --fixed_delta rule, by brute force."""
    out = []
    for i in range(len(stamps)):
        j = int(np.argmin(np.abs(stamps - (stamps[i] + delta))))
        if j != len(stamps) - 1:
            out.append((i, j))
    return out


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(2, 80),
    delta=st.sampled_from([0.1, 0.5, 1.0, 2.0]),
)
def test_seconds_pairs_follow_the_tum_rule(seed, n, delta):
    rng = np.random.default_rng(seed)
    stamps = np.cumsum(rng.uniform(0.01, 0.3, n))
    i, j = rpe_pairs(stamps, delta, "s", "all")
    assert list(zip(i.tolist(), j.tolist(), strict=True)) == _tum_rule_pairs(stamps, delta)
    ci, cj = rpe_pairs(stamps, delta, "s", "consecutive")
    assert np.all(cj > ci) and np.all(ci[1:] >= cj[:-1])  # chained, skipping gaps
    assert set(zip(ci.tolist(), cj.tolist(), strict=True)) <= set(
        zip(i.tolist(), j.tolist(), strict=True)
    )


def test_rpe_matches_the_paper_definition_pair_by_pair():
    rng = np.random.default_rng(3)
    gt = _helix(50).T_world_cam
    est = gt.copy()
    est[:, :3, 3] += rng.normal(0, 0.01, (50, 3))
    est[:, :3, :3] = est[:, :3, :3] @ Rotation.from_rotvec(rng.normal(0, 0.02, (50, 3))).as_matrix()
    i, j = np.array([0, 5, 17]), np.array([3, 30, 49])
    trans, rot = relative_errors(gt, est, i, j)
    for k in range(3):
        Q = np.linalg.inv(gt[i[k]]) @ gt[j[k]]
        P = np.linalg.inv(est[i[k]]) @ est[j[k]]
        E = np.linalg.inv(Q) @ P
        assert trans[k] == pytest.approx(np.linalg.norm(E[:3, 3]), abs=1e-12)
        assert rot[k] == pytest.approx(np.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()))


def test_rotation_angle_is_exact_near_zero_and_half_turn():
    angles = np.array([0.0, 1e-9, 1e-4, 0.5, 90.0, 179.9999, 180.0])
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    R = Rotation.from_rotvec(np.radians(angles)[:, None] * axis).as_matrix()
    np.testing.assert_allclose(rotation_angle_deg(R), angles, atol=1e-9)


def test_statistics_are_evos():
    e = np.array([1.0, 2.0, 2.0, 7.0])
    s = ErrorStats.of(e)
    assert s.rmse == pytest.approx(np.sqrt(58 / 4))
    assert (s.mean, s.median, s.min, s.max, s.count) == (3.0, 2.0, 1.0, 7.0, 4)
    assert s.std == pytest.approx(np.std(e))  # population std, as evo


def test_low_match_ratio_warns_once(caplog):
    gt = _helix(300)
    est = Trajectory(
        np.concatenate([gt.timestamps_s[:200], gt.timestamps_s[-1] + 1 + np.arange(100)]),
        np.concatenate([gt.T_world_cam[:200], gt.T_world_cam[:100]]),
    )
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        r = _run(est, gt)
    assert r.matches.matched == 200 and r.matches.unmatched_estimate == 100
    lines = [rec.getMessage() for rec in caplog.records]
    assert len(lines) == 1 and "only 200 of 300 poses (66.7%)" in lines[0]


def test_no_rpe_pair_is_a_warning_not_an_error(caplog):
    gt = _helix(5)
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        r = _run(gt, gt, delta=10)
    assert r.rpe is None and "no pair 10 f apart" in r.rpe_note
    assert r.ate_trans_m.max < 1e-9


def test_matrix_files_pair_by_index_and_refuse_time():
    gt = _helix(20)
    untimed = Trajectory(np.arange(20.0), gt.T_world_cam)
    r = evaluate_trajectory(untimed, untimed, EvaluateConfig(), "est", "kitti", "replica")
    assert r.matches.mode == "index" and r.ate_trans_m.max < 1e-9
    with pytest.raises(EvaluationError, match=r"--match time needs timestamps.*est \(kitti\)"):
        evaluate_trajectory(untimed, gt, EvaluateConfig(match="time"), "est", "kitti", "tum")
    with pytest.raises(EvaluationError, match="--delta-unit s needs timestamps"):
        evaluate_trajectory(untimed, gt, EvaluateConfig(delta_unit="s"), "est", "tum", "replica")


def test_index_matching_of_timed_files_ignores_stamps():
    gt = _helix(50)
    late = Trajectory(gt.timestamps_s + 100.0, gt.T_world_cam)
    assert _run(late, gt, match="index").ate_trans_m.max < 1e-9
    with pytest.raises(EvaluationError, match=r"no pose of est within 0\.02 s"):
        _run(late, gt)
    assert _run(late, gt, offset_s=-100.0).matches.matched == 50


@pytest.mark.parametrize(
    ("cfg", "match"),
    [
        ({"delta": 1.5}, "whole number of frames"),
        ({"delta": 0}, "delta must be positive"),
        ({"max_diff_s": -1.0}, "max_diff_s must be >= 0"),
        ({"align_first": 0}, "align_first must be >= 1"),
        ({"min_match_ratio": 2.0}, r"min_match_ratio must be in \[0, 1\]"),
    ],
)
def test_bad_settings_name_the_key(cfg, match):
    gt = _helix(10)
    with pytest.raises(ConfigError, match=match):
        _run(gt, gt, **cfg)


def test_too_few_pairs_to_align():
    gt = _helix(30)
    few = Trajectory(gt.timestamps_s[:2], gt.T_world_cam[:2])
    with pytest.raises(EvaluationError, match="est: cannot fit an alignment to 2 matched"):
        _run(few, gt)
    assert _run(few, gt, align="origin").ate_trans_m.max < 1e-9


def test_a_rotation_ate_made_by_the_fit_s_turn_is_called_so():
    """A camera turning in place whose positions are off by a turn about the centre:
    the SE(3) fit turns the exact orientations by as much, and the note says that the
    rotation ATE is the fit's, not the tracker's (fr1/rpy: 15.7 deg against 2.6 deg
    aligned at the first pose). A walk with a small error gets no note."""
    from nidtools.config import EvaluateConfig
    from nidtools.evaluate.trajectory_metrics import evaluate_trajectory
    from nidtools.geometry import so3_exp
    from nidtools.trajectory import Trajectory

    n = 120
    t = np.arange(n) * 0.033 + 1e9
    T_gt = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):  # looking around, the head 1-2 cm off a fixed point
        T_gt[k, :3, :3] = so3_exp(np.array([0.3 * np.sin(k / 9), 0.8 * np.sin(k / 15), 0.0]))
        T_gt[k, :3, 3] = 0.02 * np.array([np.cos(k / 7), np.sin(k / 11), 0.3 * np.sin(k / 5)])
    T_est = T_gt.copy()
    turn = so3_exp(np.array([0.0, 0.0, np.radians(20.0)]))
    T_est[:, :3, 3] = T_gt[:, :3, 3] @ turn.T  # positions off by a turn, orientations exact
    result = evaluate_trajectory(Trajectory(t, T_est), Trajectory(t, T_gt), EvaluateConfig())
    assert result.ate_rot_deg.rmse > 15 and result.rotation_at_first_deg < 1e-6
    assert "fit's turn" in result.rotation_turn_note
    walk = T_gt.copy()
    walk[:, :3, 3] += np.linspace(0, 2.0, n)[:, None] * np.array([1.0, 0.3, 0.0])
    noisy = walk.copy()
    noisy[:, :3, 3] += np.random.default_rng(0).normal(0, 0.005, (n, 3))
    plain = evaluate_trajectory(Trajectory(t, noisy), Trajectory(t, walk), EvaluateConfig())
    assert plain.rotation_turn_note == ""


def test_a_delta_longer_than_the_trajectory_gives_no_pair_whatever_its_size():
    # TUM stamps (1.3e9 s) 0.033 s apart: t + 1e15 rounds so that neighbours tie, and
    # the nearest-stamp rule kept 80 pairs to the second-to-last pose.
    stamps = 1305031102.175 + np.arange(80) * 0.033
    for delta in (3.0, 1e6, 1e15):
        for pairs in ("all", "consecutive"):
            i, _ = rpe_pairs(stamps, delta, "s", pairs)
            assert len(i) == 0, (delta, pairs)
    assert len(rpe_pairs(stamps, 1.0, "s", "all")[0]) == 49  # poses 0-48: 30 on, not the last
