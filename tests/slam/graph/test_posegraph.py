"""The keyframe pose graph: its Lie-group algebra and what Gauss-Newton recovers."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nidtools.geometry import adjoint, invert_pose, se3_exp, se3_log
from nidtools.slam.graph.posegraph import Edge, edge_cost, information_from_hessian, optimize

twists = st.lists(st.floats(-0.5, 0.5, allow_nan=False), min_size=6, max_size=6).map(
    lambda v: np.asarray(v)
)


@settings(max_examples=50, deadline=None)
@given(twists, twists)
def test_adjoint_moves_a_twist_across_a_transform(a, b):
    T = se3_exp(a)
    xi = 1e-3 * b
    np.testing.assert_allclose(
        T @ se3_exp(xi) @ invert_pose(T), se3_exp(adjoint(T) @ xi), atol=1e-9
    )


def test_information_follows_the_error_into_the_edge_frame():
    """A left perturbation eps of T_ref_cur is the right one Ad(T^-1) eps, so the cost
    of a perturbed measurement is the same in both frames."""
    rng = np.random.default_rng(0)
    T = se3_exp(rng.normal(0, 0.3, 6))
    A = rng.normal(size=(6, 6))
    H = A @ A.T + np.eye(6)
    eps = rng.normal(0, 1e-4, 6)
    e = se3_log(invert_pose(T) @ se3_exp(eps) @ T)
    Omega = information_from_hessian(H, T)
    assert e @ Omega @ e == pytest.approx(eps @ H @ eps, rel=1e-6)


def _chain(rng, n, noise):
    """True poses of a wandering chain, and odometry and skip edges with noise."""
    true = [np.eye(4)]
    for _ in range(n - 1):
        true.append(true[-1] @ se3_exp(np.r_[rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3)]))

    def measured(i, j):
        return invert_pose(true[i]) @ true[j] @ se3_exp(rng.normal(0, noise, 6))

    odometry = [Edge(k - 1, k, measured(k - 1, k), np.eye(6)) for k in range(1, n)]
    skips = [Edge(k - 2, k, measured(k - 2, k), np.eye(6)) for k in range(2, n)]
    return true, odometry, skips


def _dead_reckoning(odometry):
    poses = {0: np.eye(4)}
    for e in odometry:
        poses[e.j] = poses[e.i] @ e.T_i_j
    return poses


def _mean_error_m(poses, true):
    return float(np.mean([np.linalg.norm(poses[k][:3, 3] - true[k][:3, 3]) for k in poses]))


def test_exact_constraints_give_the_true_poses_back():
    rng = np.random.default_rng(1)
    true, odometry, skips = _chain(rng, 12, noise=0.0)
    start = {k: T @ se3_exp(rng.normal(0, 0.01, 6)) for k, T in enumerate(true)}
    start[0] = true[0]
    out = optimize(start, odometry + skips, fixed={0}, iterations=20)
    for k in range(12):
        np.testing.assert_allclose(out[k], true[k], atol=1e-7)


def test_more_constraints_lower_the_drift_of_odometry():
    rng = np.random.default_rng(2)
    true, odometry, skips = _chain(rng, 30, noise=0.004)
    loop = Edge(0, 29, invert_pose(true[0]) @ true[29], 100 * np.eye(6))
    start = _dead_reckoning(odometry)
    out = optimize(start, odometry + skips + [loop], fixed={0}, iterations=20)
    assert _mean_error_m(out, true) < 0.5 * _mean_error_m(start, true)
    assert edge_cost(odometry + skips + [loop], out) < edge_cost(odometry + skips + [loop], start)


def test_fixed_nodes_stay_and_a_chain_alone_does_not_move():
    rng = np.random.default_rng(3)
    _, odometry, _ = _chain(rng, 8, noise=0.003)
    start = _dead_reckoning(odometry)
    out = optimize(start, odometry, fixed={0}, iterations=10)
    np.testing.assert_array_equal(out[0], start[0])
    for k in start:  # odometry alone is already its own optimum
        np.testing.assert_allclose(out[k], start[k], atol=1e-9)
    assert optimize(start, odometry, fixed=set(start)) == start


def test_edges_to_nodes_outside_the_graph_are_ignored():
    rng = np.random.default_rng(4)
    _, odometry, skips = _chain(rng, 6, noise=0.002)
    start = _dead_reckoning(odometry)
    stray = Edge(2, 99, np.eye(4), np.eye(6))
    a = optimize(start, odometry + skips, fixed={0})
    b = optimize(start, [*odometry, *skips, stray], fixed={0})
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_batched_twists_and_adjoints_match_the_single_ones():
    from nidtools.geometry import adjoint_many, se3_log_many

    rng = np.random.default_rng(2)
    xis = [rng.normal(0, s, 6) for s in (1e-9, 1e-4, 0.1, 1.0) for _ in range(5)]
    near_pi = np.array([0.1, 0.2, 0.3, np.pi - 1e-5, 0.0, 0.0])  # the symmetric-part branch
    T = np.stack([se3_exp(x) for x in [*xis, near_pi]])
    np.testing.assert_allclose(se3_log_many(T), np.stack([se3_log(t) for t in T]), atol=1e-12)
    np.testing.assert_allclose(adjoint_many(T), np.stack([adjoint(t) for t in T]), atol=1e-15)


def test_a_long_graph_with_loops_gives_the_true_poses_back():
    # 200 keyframes with loop edges across the graph: the size of a long recording,
    # where the normal equations are solved sparse.
    rng = np.random.default_rng(5)
    true, odometry, skips = _chain(rng, 200, noise=0.0)
    loops = [
        Edge(int(i), int(j), invert_pose(true[i]) @ true[j], np.eye(6))
        for i, j in rng.integers(0, 200, size=(60, 2))
        if i != j
    ]
    start = {k: T @ se3_exp(rng.normal(0, 0.01, 6)) for k, T in enumerate(true)}
    start[0] = true[0]
    out = optimize(start, odometry + skips + loops, fixed={0}, iterations=20)
    for k in range(200):
        np.testing.assert_allclose(out[k], true[k], atol=1e-7)


def test_a_free_node_no_edge_touches_stays_where_it_is():
    rng = np.random.default_rng(6)
    true, odometry, _ = _chain(rng, 5, noise=0.002)
    start = _dead_reckoning(odometry)
    start[7] = se3_exp(rng.normal(0, 0.5, 6))
    loop = Edge(0, 4, invert_pose(true[0]) @ true[4], np.eye(6))
    out = optimize(start, [*odometry, loop], fixed={0})
    np.testing.assert_allclose(out[7], start[7], atol=1e-12)
    assert edge_cost([*odometry, loop], out) < edge_cost([*odometry, loop], start)
