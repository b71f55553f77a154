"""The motion ratios and the drift (``nidtools.evaluate.motion_scale``) against
trajectories whose errors are known by construction."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from nidtools.config import EvaluateConfig
from nidtools.evaluate.motion_scale import fit_body_rotation, motion_scale
from nidtools.evaluate.trajectory_metrics import evaluate_trajectory
from nidtools.geometry import rotation_angle_deg, se3_exp, se3_log, so3_exp
from nidtools.trajectory import Trajectory


def _walk(n: int = 300, seed: int = 0) -> np.ndarray:
    """(n, 4, 4) a hand-held camera's smooth path (30 Hz)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30
    T = np.empty((n, 4, 4))
    phase = rng.uniform(0, 2 * np.pi, 6)
    for i, ti in enumerate(t):
        xi = np.array(
            [0.3 * np.sin(0.7 * ti + phase[0]), 0.1 * ti, 0.2 * np.sin(0.5 * ti + phase[2]),
             0.3 * np.sin(0.9 * ti + phase[3]), 0.4 * np.sin(0.6 * ti + phase[4]),
             0.2 * np.sin(1.1 * ti + phase[5])]
        )  # fmt: skip
        T[i] = se3_exp(xi)
    return T


def _scaled(T: np.ndarray, rot: float = 1.0, trans: float = 1.0) -> np.ndarray:
    """The same path with every frame-to-frame rotation and translation scaled."""
    out = [T[0].copy()]
    for a, b in itertools.pairwise(T):
        d = np.linalg.inv(a) @ b
        xi = se3_log(d)
        step = np.eye(4)
        step[:3, :3] = so3_exp(rot * xi[3:])
        step[:3, 3] = trans * d[:3, 3]
        out.append(out[-1] @ step)
    return np.stack(out)


def test_a_perfect_estimate_moves_as_the_truth():
    T = _walk()
    ms = motion_scale(T, T, 10, (0.0, 0.0))
    assert ms is not None
    assert ms.rot_ratio == pytest.approx(1.0) and ms.trans_ratio == pytest.approx(1.0)
    assert ms.windows == len(T) - 10 and ms.gt_rot_deg > 0.5 and ms.gt_trans_m > 0.005


@pytest.mark.parametrize("rot, trans", [(1.2, 1.0), (1.0, 1.5), (0.9, 1.1)])
def test_an_estimate_that_turns_or_moves_too_far_shows_by_how_much(rot, trans):
    """Every step's rotation scaled by ``rot`` and translation by ``trans``: over
    10-frame windows the ratios read them back (within 2%: a window's angle is not the
    exact sum of its steps')."""
    T = _walk()
    ms = motion_scale(T, _scaled(T, rot, trans), 10)
    assert ms is not None
    assert ms.rot_ratio == pytest.approx(rot, rel=0.02)
    assert ms.trans_ratio == pytest.approx(trans, rel=0.02)


def test_too_few_poses_give_no_ratios():
    T = _walk(10)
    assert motion_scale(T, T, 10) is None


def _body(angle_deg: float) -> np.ndarray:
    axis = np.array([0.3, -0.8, 0.5])
    return so3_exp(np.radians(angle_deg) * axis / np.linalg.norm(axis))


def test_a_constant_body_rotation_is_found_from_the_motions():
    """A ground truth of a marker frame turned 174 deg from the camera (Bonn's):
    ``R_gt = R_world R_est R_cam_body``, with another world frame and noise on the
    estimate; the fit returns ``R_cam_body`` to a fraction of a degree."""
    est = _walk()
    R_body = _body(174.0)
    world = se3_exp(np.array([1.0, -2.0, 0.5, 0.2, -1.0, 0.3]))
    gt = world @ est
    gt[:, :3, :3] = gt[:, :3, :3] @ R_body
    rng = np.random.default_rng(1)
    noisy = est @ np.stack([se3_exp(rng.normal(0, 2e-4, 6)) for _ in est])
    R = fit_body_rotation(gt, noisy, 10)
    assert rotation_angle_deg((R.T @ R_body)[None])[0] < 0.2


def _trajectory(T: np.ndarray) -> Trajectory:
    return Trajectory(np.arange(len(T)) / 30.0, T)


def test_evaluate_removes_a_marker_frame_and_keeps_evos_translation_ate():
    """With the body rotation left in, the rotation ATE reads 174 deg and the RPE and
    drift compare different frames; ``auto`` removes it (and says so), ``none`` keeps
    evo's numbers. The translation ATE is the same either way."""
    est = _walk()
    gt = est.copy()
    gt[:, :3, :3] = gt[:, :3, :3] @ _body(174.0)
    auto = evaluate_trajectory(_trajectory(est), _trajectory(gt), EvaluateConfig())
    none = evaluate_trajectory(
        _trajectory(est), _trajectory(gt), EvaluateConfig(body_rotation="none")
    )
    assert auto.body_rotation_deg == pytest.approx(174.0, abs=0.1)
    assert none.body_rotation_deg is None
    assert none.ate_rot_deg.mean == pytest.approx(174.0, abs=0.1)
    assert auto.ate_rot_deg.mean < 0.1 and auto.rpe is not None and none.rpe is not None
    assert auto.rpe.rot_deg.rmse < 1e-6 < none.rpe.rot_deg.rmse
    assert auto.ate_trans_m.rmse == pytest.approx(none.ate_trans_m.rmse, abs=1e-12)
    assert auto.motion is not None and auto.motion.drift_trans_m_per_s == pytest.approx(0, abs=1e-9)


@pytest.mark.parametrize("step", [0.005, 0.01])
def test_a_tracker_that_drifts_is_not_taken_for_a_marker_frame(step):
    """An estimate whose error accumulates along the path (a random walk of ``step``
    per frame: 14 and 26 deg mean rotation error) is no constant body rotation, though
    the fit finds one of 17 and 35 deg: ``auto`` removes nothing, ``fit`` would. Broken
    by a bare angle threshold (5 deg: both; 30 deg without the halved-error check: the
    second)."""
    gt = _walk()
    rng = np.random.default_rng(0)
    drift, est = np.eye(4), []
    for T in gt:
        drift = drift @ se3_exp(rng.normal(0, step, 6))
        est.append(T @ drift)
    res = evaluate_trajectory(_trajectory(np.stack(est)), _trajectory(gt), EvaluateConfig())
    assert res.body_rotation_deg is None
    fit = EvaluateConfig(body_rotation="fit")
    forced = evaluate_trajectory(_trajectory(np.stack(est)), _trajectory(gt), fit)
    assert forced.body_rotation_deg is not None and forced.body_rotation_deg > 15
