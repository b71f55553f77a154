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
from scipy import sparse
from scipy.sparse import linalg as sparse_linalg

from nidtools.geometry import (
    adjoint,
    adjoint_many,
    invert_pose,
    orthonormalize_poses,
    se3_exp_many,
    se3_log,
    se3_log_many,
)

_SIX = np.arange(6)


def information_from_hessian(hessian: np.ndarray, T_ref_cur: np.ndarray) -> np.ndarray:
    """(6, 6) information of an edge ``(ref, cur)`` from an alignment's Hessian.

    The alignment's uncertainty is a left perturbation ``exp(eps) T_ref_cur``; the
    edge error is the right one, ``e = Ad(T_ref_cur^-1) eps``, so
    ``Omega = Ad(T_ref_cur)^T H Ad(T_ref_cur)``.
    """
    A = adjoint(T_ref_cur)
    return A.T @ hessian @ A


@dataclass
class EdgeMeasurement:
    """The relative pose of two keyframes, measured for the pose graph.

    Attributes:
        T_a_b: (4, 4) keyframe b in keyframe a's frame.
        hessian: (6, 6) its information (as :attr:`TrackResult.hessian`).
        inlier_share: share of b's valid pixels matched in a.
    """

    T_a_b: np.ndarray
    hessian: np.ndarray
    inlier_share: float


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


class _Edges:
    """The used edges as arrays: endpoints, inverse measurements, informations."""

    def __init__(self, edges: list[Edge], node: dict[int, int]):
        self.i = np.array([node[e.i] for e in edges], dtype=np.int64)
        self.j = np.array([node[e.j] for e in edges], dtype=np.int64)
        self.inv_T_i_j = invert_pose(np.stack([e.T_i_j for e in edges]).astype(np.float64))
        self.information = np.stack([e.information for e in edges]).astype(np.float64)

    def errors(self, poses: np.ndarray) -> np.ndarray:
        """(E, 6) :meth:`Edge.error` of every edge at (N, 4, 4) poses."""
        return se3_log_many(self.inv_T_i_j @ invert_pose(poses[self.i]) @ poses[self.j])

    def cost(self, poses: np.ndarray) -> float:
        r = self.errors(poses)
        return float(np.einsum("ea,eab,eb->", r, self.information, r))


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

    The edges' errors, Jacobians and blocks are computed for all edges at once (numpy
    batches; per edge in Python they took 50 ms a keyframe on fr1/rpy from 600), the
    normal equations solved sparse, and the free nodes moved at once.
    """
    free = [k for k in sorted(poses) if k not in fixed]
    if not free or not fixed:
        return dict(poses)
    ids = sorted(poses)
    node = {k: n for n, k in enumerate(ids)}
    used = [
        e
        for e in edges
        if e.i in poses
        and e.j in poses
        and e.i != e.j
        and np.isfinite(e.T_i_j).all()
        and np.isfinite(e.information).all()
    ]
    if not used:
        return {k: np.asarray(T, dtype=np.float64).copy() for k, T in poses.items()}
    graph = _Edges(used, node)
    # Free node -> its column block; fixed nodes -> -1 (no block).
    col = np.full(len(ids), -1, dtype=np.int64)
    for c, k in enumerate(free):
        col[node[k]] = c
    ci, cj = col[graph.i], col[graph.j]
    free_n = np.array([node[k] for k in free], dtype=np.int64)
    cur = np.stack([np.asarray(poses[k], dtype=np.float64) for k in ids])
    cost = graph.cost(cur)
    F = len(free)
    for _ in range(iterations):
        r = graph.errors(cur)
        Jj = adjoint_many(invert_pose(cur[graph.j]))  # d e / d delta_j; -Jj for delta_i
        JtO = np.swapaxes(Jj, 1, 2) @ graph.information
        M = JtO @ Jj  # (E, 6, 6): Jj^T Omega Jj
        g = (JtO @ r[:, :, None])[..., 0]  # (E, 6): Jj^T Omega e
        # H is block-sparse (a chain and a few loop edges per keyframe): assembled and
        # solved as a sparse matrix, since a dense solve grows with the cube of the
        # keyframe count (a step at 200 keyframes: 38 ms dense, 8 ms sparse).
        R_blk, C_blk, D_blk = [], [], []
        for rows, cols, sign in ((ci, ci, 1.0), (cj, cj, 1.0), (ci, cj, -1.0), (cj, ci, -1.0)):
            keep = (rows >= 0) & (cols >= 0)
            R_blk.append(rows[keep])
            C_blk.append(cols[keep])
            D_blk.append(sign * M[keep])
        R6 = 6 * np.concatenate(R_blk)[:, None, None] + _SIX[None, :, None]
        C6 = 6 * np.concatenate(C_blk)[:, None, None] + _SIX[None, None, :]
        D = np.concatenate(D_blk)
        H = sparse.coo_matrix(
            (
                D.ravel(),
                (np.broadcast_to(R6, D.shape).ravel(), np.broadcast_to(C6, D.shape).ravel()),
            ),
            shape=(6 * F, 6 * F),
        ).tocsc()
        b = np.zeros((F, 6))
        keep_i, keep_j = ci >= 0, cj >= 0
        np.add.at(b, ci[keep_i], -g[keep_i])
        np.add.at(b, cj[keep_j], g[keep_j])
        # A tiny damping keeps nodes that only fixed ones constrain well posed.
        damping = 1e-9 * (np.abs(H.diagonal()).max(initial=0.0) + 1.0)
        H = H + damping * sparse.identity(6 * F, format="csc")
        try:  # H is symmetric positive definite: a symmetric ordering, no pivoting
            lu = sparse_linalg.splu(
                H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )  # fmt: skip
        except RuntimeError:  # exactly singular
            break
        delta = -lu.solve(b.reshape(-1))
        if not np.isfinite(delta).all():
            break
        trial = cur.copy()
        trial[free_n] = orthonormalize_poses(se3_exp_many(delta.reshape(F, 6)) @ cur[free_n])
        new_cost = graph.cost(trial)
        if not np.isfinite(new_cost) or new_cost > cost:
            break
        cur, cost = trial, new_cost
        if np.abs(delta).max() < tolerance:
            break
    return {k: cur[node[k]] for k in ids}
