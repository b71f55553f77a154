"""A pose graph over keyframes: relative-pose constraints from dense alignment, solved
by Gauss-Newton on SE(3).

Nodes are keyframe poses ``T_world_kf``; an edge ``(i, j, T_i_j, Omega)`` says that
dense alignment measured ``T_i_j`` (keyframe ``j`` in keyframe ``i``'s frame) with
information ``Omega`` (6, 6). The error of an edge is

    e_ij = log(T_i_j^-1  T_world_i^-1  T_world_j)        (a twist in j's frame)

and the solver minimises ``sum e_ij^T Omega_ij e_ij`` with left (world-frame)
perturbations ``T <- exp(delta) T``. With ``e`` small, ``d e / d delta_j =
Ad(T_world_j^-1)`` and ``d e / d delta_i = -Ad(T_world_j^-1)`` (the usual
first-order Jacobians, as in g2o's SE3 edge with J_r^-1 ~ I), enough for the few
millimetres and tenths of a degree that separate the graph from the tracked poses.

The information of an alignment comes from its Gauss-Newton Hessian, which is
written for a left perturbation of ``T_ref_cur``; :func:`information_from_hessian`
moves it into the edge's frame. Twists are ``(rho, phi)``, translation first, as in
:func:`nidtools.geometry.se3_exp`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nidtools.geometry import invert_pose, orthonormalize_pose, se3_exp, se3_log, skew


def adjoint(T: np.ndarray) -> np.ndarray:
    """(6, 6) adjoint of a rigid transform for twists ``(rho, phi)``:
    ``T exp(xi) T^-1 = exp(Ad(T) xi)``."""
    R, t = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[:3, 3:] = skew(t) @ R
    A[3:, 3:] = R
    return A


def information_from_hessian(hessian: np.ndarray, T_ref_cur: np.ndarray) -> np.ndarray:
    """(6, 6) information of an edge ``(ref, cur)`` from an alignment's Hessian.

    The alignment's uncertainty is a left perturbation ``exp(eps) T_ref_cur``; the
    edge error is the right one, ``e = Ad(T_ref_cur^-1) eps``, so
    ``Omega = Ad(T_ref_cur)^T H Ad(T_ref_cur)``.
    """
    A = adjoint(T_ref_cur)
    return A.T @ hessian @ A


@dataclass
class Edge:
    """A relative-pose constraint ``T_i_j`` between keyframes ``i`` and ``j``."""

    i: int
    j: int
    T_i_j: np.ndarray
    information: np.ndarray

    def error(self, T_world_i: np.ndarray, T_world_j: np.ndarray) -> np.ndarray:
        """(6,) twist error in ``j``'s frame."""
        return se3_log(invert_pose(self.T_i_j) @ invert_pose(T_world_i) @ T_world_j)


def edge_cost(edges: list[Edge], poses: dict[int, np.ndarray]) -> float:
    """``sum e^T Omega e`` over the edges whose nodes are in ``poses``."""
    total = 0.0
    for e in edges:
        if e.i in poses and e.j in poses:
            r = e.error(poses[e.i], poses[e.j])
            total += float(r @ e.information @ r)
    return total


def optimize(
    poses: dict[int, np.ndarray],
    edges: list[Edge],
    fixed: set[int],
    iterations: int = 10,
    tolerance: float = 1e-7,
) -> dict[int, np.ndarray]:
    """Gauss-Newton on the nodes in ``poses`` not in ``fixed``.

    Args:
        poses: node id -> (4, 4) ``T_world_kf``, the starting point.
        edges: constraints; edges touching a node outside ``poses``, and non-finite
            ones, are ignored.
        fixed: nodes held where they are (at least one, or the graph floats).

    Returns:
        node id -> optimised (4, 4) pose (fixed nodes unchanged). Stops early when a
        step is below ``tolerance`` (twist norm) or would raise the cost.
    """
    free = [k for k in sorted(poses) if k not in fixed]
    if not free or not fixed:
        return dict(poses)
    col = {k: n for n, k in enumerate(free)}
    used = [
        e
        for e in edges
        if e.i in poses
        and e.j in poses
        and e.i != e.j
        and np.isfinite(e.T_i_j).all()
        and np.isfinite(e.information).all()
    ]
    cur = {k: np.asarray(T, dtype=np.float64).copy() for k, T in poses.items()}
    cost = edge_cost(used, cur)
    n = 6 * len(free)
    for _ in range(iterations):
        H = np.zeros((n, n))
        b = np.zeros(n)
        for e in used:
            r = e.error(cur[e.i], cur[e.j])
            Jj = adjoint(invert_pose(cur[e.j]))
            blocks = []
            if e.i in col:
                blocks.append((col[e.i], -Jj))
            if e.j in col:
                blocks.append((col[e.j], Jj))
            for a, Ja in blocks:
                sa = slice(6 * a, 6 * a + 6)
                b[sa] += Ja.T @ e.information @ r
                for c, Jc in blocks:
                    H[sa, 6 * c : 6 * c + 6] += Ja.T @ e.information @ Jc
        # A tiny damping keeps nodes that only fixed ones constrain well posed.
        H[np.diag_indices(n)] += 1e-9 * (np.abs(np.diag(H)).max() + 1.0)
        try:
            delta = -np.linalg.solve(H, b)
        except np.linalg.LinAlgError:
            break
        trial = dict(cur)
        for k, c in col.items():
            trial[k] = orthonormalize_pose(se3_exp(delta[6 * c : 6 * c + 6]) @ cur[k])
        new_cost = edge_cost(used, trial)
        if not np.isfinite(new_cost) or new_cost > cost:
            break
        cur, cost = trial, new_cost
        if np.abs(delta).max() < tolerance:
            break
    return cur
