"""Umeyama alignment: exact recovery of planted transforms, and its properties."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from nidtools.errors import EvaluationError
from nidtools.evaluate.alignment import estimate_alignment, umeyama
from nidtools.geometry import pose_from_quat_xyzw


def _points(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0, 1, (n, 3)) * rng.uniform(0.1, 3, 3)


seeds = st.integers(0, 2**31)


@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(3, 60), log_scale=st.floats(-3, 3))
def test_recovers_planted_sim3(seed, n, log_scale):
    rng = np.random.default_rng(seed)
    x = _points(seed, n)
    R = Rotation.random(random_state=seed).as_matrix()
    t = rng.uniform(-10, 10, 3)
    c = float(np.exp(log_scale))
    y = c * x @ R.T + t
    R_fit, t_fit, c_fit = umeyama(x, y, with_scale=True)
    np.testing.assert_allclose(R_fit, R, atol=1e-8)
    np.testing.assert_allclose(t_fit, t, atol=1e-7 * max(1, c))
    assert c_fit == pytest.approx(c, rel=1e-9)
    R_fit, t_fit, c_fit = umeyama(x, x @ R.T + t)
    np.testing.assert_allclose(R_fit, R, atol=1e-8)
    np.testing.assert_allclose(t_fit, t, atol=1e-7)
    assert c_fit == 1.0
    assert np.linalg.det(R_fit) == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(4, 40), noise=st.floats(0.001, 0.5))
def test_is_the_least_squares_optimum(seed, n, noise):
    """No nearby transform fits better; Sim(3) fits at least as well as SE(3)."""
    rng = np.random.default_rng(seed)
    x = _points(seed, n)
    y = x @ Rotation.random(random_state=seed).as_matrix().T + rng.normal(0, noise, (n, 3))

    def cost(R, t, c):
        return float(np.sum((y - (c * x @ R.T + t)) ** 2))

    R, t, _ = umeyama(x, y)
    best = cost(R, t, 1.0)
    for _ in range(10):
        dR = Rotation.from_rotvec(rng.normal(0, 1e-3, 3)).as_matrix()
        assert cost(dR @ R, t + rng.normal(0, 1e-3, 3), 1.0) >= best - 1e-12
    Rs, ts, cs = umeyama(x, y, with_scale=True)
    assert cost(Rs, ts, cs) <= best + 1e-9


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n=st.integers(3, 40))
def test_aligned_copy_of_any_rigid_motion_coincides(seed, n):
    rng = np.random.default_rng(seed)
    T_gt = pose_from_quat_xyzw(_points(seed, n), Rotation.random(n, random_state=seed).as_quat())
    G = pose_from_quat_xyzw(rng.uniform(-5, 5, 3), Rotation.random(random_state=seed + 1).as_quat())
    T_est = G @ T_gt
    for mode in ("se3", "sim3", "origin"):
        aligned = estimate_alignment(T_est, T_gt, mode).apply(T_est)
        np.testing.assert_allclose(aligned, T_gt, atol=1e-8)


def test_align_first_uses_only_the_first_poses():
    x = _points(0, 50)
    y = x.copy()
    y[20:] += [5.0, 0, 0]  # the later part is off: only the first 20 fit exactly
    T_est = pose_from_quat_xyzw(x, np.tile([0, 0, 0, 1.0], (50, 1)))
    T_gt = pose_from_quat_xyzw(y, np.tile([0, 0, 0, 1.0], (50, 1)))
    a = estimate_alignment(T_est, T_gt, "se3", first_n=20)
    assert a.poses_used == 20
    np.testing.assert_allclose(a.rotation, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(a.translation, 0, atol=1e-9)
    assert estimate_alignment(T_est, T_gt, "se3", first_n=500).poses_used == 50


def test_origin_and_none():
    T = pose_from_quat_xyzw(_points(1, 5), Rotation.random(5, random_state=1).as_quat())
    G = pose_from_quat_xyzw(np.array([1.0, 2, 3]), np.array([0, 0, np.sin(0.3), np.cos(0.3)]))
    a = estimate_alignment(G @ T, T, "origin")
    np.testing.assert_allclose(a.matrix, np.linalg.inv(G), atol=1e-12)
    n = estimate_alignment(G @ T, T, "none")
    np.testing.assert_array_equal(n.apply(G @ T), G @ T)
    assert n.to_dict()["scale"] == 1.0


@pytest.mark.parametrize(
    ("points", "match"),
    [(np.zeros((2, 3)), "at least 3"), (np.zeros((10, 3)), "collinear or coincident")],
)
def test_degenerate_fits_are_refused(points, match):
    with pytest.raises(EvaluationError, match=match):
        umeyama(points, points + 1)


def test_collinear_positions_align_with_a_warning(caplog):
    # A micrometre off the line: the covariance's second singular value is then clearly
    # above machine epsilon whatever LAPACK rounds to (exactly collinear points are evo's
    # refusal, and numpy 2.5 gives an exact 0 there where 2.4 gave 1e-14).
    x = np.outer(np.arange(10.0), [1, 2, 3])
    x[::2, 0] += 1e-6
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        R, t, _ = umeyama(x, x + 1)
    np.testing.assert_allclose(x @ R.T + t, x + 1, atol=1e-9)  # positions still fit
    assert "lie on a line" in caplog.text
