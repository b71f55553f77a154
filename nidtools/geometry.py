"""Shared geometry, and the one place where nidtools' conventions are written down.

Conventions (every module, artifact and file follows them):

* **Poses** are 4x4 homogeneous matrices ``T_world_cam`` that map points from the
  camera frame to the world frame: ``p_world = T_world_cam @ p_cam``. A name
  ``T_a_b`` always maps frame ``b`` into frame ``a``, so chains read
  ``T_a_c = T_a_b @ T_b_c``.
* **Camera axes** are OpenCV's: x right, y down, z forward (the viewing direction).
  This is also the TUM RGB-D and Replica (NICE-SLAM layout) convention; OpenGL/NeRF
  axes (y up, z backward) are never used.
* **Units**: metres and seconds. Depth images are float32 metres along the optical
  axis (z, not ray length); ``0`` marks an invalid measurement.
* **Quaternions** are Hamilton, scalar last, ``quat_xyzw``, as in TUM files and
  scipy. evo's Python API uses ``wxyz``; converters live at that edge only.
* **Precision**: float64 at I/O and for metrics, float32 on the hot path (images,
  rays, the map).
* **Pixels**: ``(u, v)`` = (column, row); pixel centres sit at integer coordinates,
  as in OpenCV's intrinsics.

Shapes in docstrings use ``N`` for a batch of points or poses and ``H, W`` for image
height and width.

SO(3) and SE(3) live here and nowhere else: exp and log (one, batched, compiled for the
alignment loops, and in torch for optimising poses), adjoints. A twist is
``xi = (rho, phi)``, translation part first; ``se3_exp(xi) @ T`` perturbs ``T`` on the
left.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from nidtools.errors import ShapeError
from nidtools.jit import njit

if TYPE_CHECKING:
    import torch

__all__ = [
    "check_shape",
    "interpolate_poses",
    "invert_pose",
    "pose_from_quat_xyzw",
    "quat_xyzw_from_rotmat",
    "quat_xyzw_to_rotmat",
    "transform_points",
]


def check_shape(array: np.ndarray, expected: Sequence[int | None], name: str) -> None:
    """Raise :class:`ShapeError` unless ``array.shape`` matches ``expected``.

    ``None`` in ``expected`` matches any size; a leading ``...`` is not supported on
    purpose, so that every public entry point states its full shape.
    """
    shape = tuple(np.shape(array))
    ok = len(shape) == len(expected) and all(
        e is None or s == e for s, e in zip(shape, expected, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise ShapeError(f"{name} has shape {shape}, expected {want}")


def quat_xyzw_to_rotmat(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices from unit quaternions.

    Args:
        quat_xyzw: (N, 4) or (4,) Hamilton quaternions, scalar last. They are
            normalised here; a zero quaternion raises.

    Returns:
        (N, 3, 3) or (3, 3) float64 rotation matrices.
    """
    q = np.asarray(quat_xyzw, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    check_shape(q, (None, 4), "quat_xyzw")
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("quaternion of zero length")
    x, y, z, w = (q / norm).T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R[0] if single else R


def quat_xyzw_from_rotmat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (scalar last, ``w >= 0``) from (N, 3, 3) or (3, 3) rotations."""
    R = np.asarray(R, dtype=np.float64)
    single = R.ndim == 2
    R = R[None] if single else R
    check_shape(R, (None, 3, 3), "R")
    # Shepperd's method: pick the largest of the four squared components for stability.
    tr = np.trace(R, axis1=1, axis2=2)
    diag = np.diagonal(R, axis1=1, axis2=2)
    cand = np.stack([diag[:, 0], diag[:, 1], diag[:, 2], tr], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(R), 4))
    for case in range(4):  # four branches, each vectorised over all matrices
        sel = k == case
        if not np.any(sel):
            continue
        r = R[sel]
        if case == 3:
            s = np.sqrt(1.0 + tr[sel]) * 2
            q[sel] = np.stack(
                [
                    (r[:, 2, 1] - r[:, 1, 2]) / s,
                    (r[:, 0, 2] - r[:, 2, 0]) / s,
                    (r[:, 1, 0] - r[:, 0, 1]) / s,
                    0.25 * s,
                ],
                axis=1,
            )
        else:
            i, j, m = case, (case + 1) % 3, (case + 2) % 3
            s = np.sqrt(1.0 + r[:, i, i] - r[:, j, j] - r[:, m, m]) * 2
            comp = np.empty((int(sel.sum()), 4))
            comp[:, i] = 0.25 * s
            comp[:, j] = (r[:, j, i] + r[:, i, j]) / s
            comp[:, m] = (r[:, m, i] + r[:, i, m]) / s
            comp[:, 3] = (r[:, m, j] - r[:, j, m]) / s
            q[sel] = comp
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    return q[0] if single else q


def pose_from_quat_xyzw(t_xyz: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """4x4 poses from translations (N, 3) and quaternions (N, 4); (N, 4, 4) float64.

    Single inputs of shape (3,) and (4,) give a single (4, 4) pose.
    """
    t = np.asarray(t_xyz, dtype=np.float64)
    single = t.ndim == 1
    t = np.atleast_2d(t)
    check_shape(t, (None, 3), "t_xyz")
    R = quat_xyzw_to_rotmat(np.atleast_2d(quat_xyzw))
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    return T[0] if single else T


def invert_pose(T_a_b: np.ndarray) -> np.ndarray:
    """Inverse of rigid (..., 4, 4) transforms: returns ``T_b_a``."""
    T = np.asarray(T_a_b)
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -Rt @ t
    out[..., 3, 3] = 1
    return out


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map (N, 3) points from frame ``b`` into frame ``a`` with a (4, 4) transform."""
    check_shape(T_a_b, (4, 4), "T_a_b")
    check_shape(points_b, (None, 3), "points_b")
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def _slerp_xyzw(q0: np.ndarray, q1: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Spherical interpolation between (N, 4) unit quaternions at fractions (N,)."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)  # take the short way round
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-8
    w0 = np.where(small, 1 - alpha, np.sin((1 - alpha) * theta) / np.where(small, 1, sin_theta))
    w1 = np.where(small, alpha, np.sin(alpha * theta) / np.where(small, 1, sin_theta))
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def interpolate_poses(
    timestamps_s: np.ndarray,
    T_world_cam: np.ndarray,
    query_s: np.ndarray,
    max_span_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses at query times, interpolated between the two bracketing samples.

    Translation is interpolated linearly and rotation by slerp. A query gets a pose
    only if the samples before and after it are at most ``max_span_s`` apart (or it
    falls exactly on one), so nothing is extrapolated past the ends of a trajectory or
    across gaps. (The bracketing samples of 30 Hz motion capture are 0.033 s apart, so
    a frame is rarely within 0.02 s of one on *both* sides, the rule this replaced.)

    Args:
        timestamps_s: (M,) strictly increasing sample times.
        T_world_cam: (M, 4, 4) sampled poses.
        query_s: (N,) query times.
        max_span_s: largest allowed time between the two bracketing samples.

    Returns:
        ``(poses, valid)``: (N, 4, 4) poses (NaN where invalid) and (N,) bool.
    """
    ts = np.asarray(timestamps_s, dtype=np.float64)
    q = np.asarray(query_s, dtype=np.float64)
    check_shape(T_world_cam, (len(ts), 4, 4), "T_world_cam")
    out = np.full((len(q), 4, 4), np.nan)
    valid = np.zeros(len(q), dtype=bool)
    if len(ts) == 0 or len(q) == 0:
        return out, valid
    hi = np.searchsorted(ts, q, side="left").clip(0, len(ts) - 1)
    lo = (hi - 1).clip(0, len(ts) - 1)
    exact = np.abs(ts[hi] - q) < 1e-9
    lo = np.where(exact, hi, lo)
    inside = (ts[lo] <= q + 1e-9) & (ts[hi] >= q - 1e-9)
    close = ts[hi] - ts[lo] <= max_span_s + 1e-9
    valid = inside & close
    if not np.any(valid):
        return out, valid
    lo_v, hi_v, q_v = lo[valid], hi[valid], q[valid]
    span = ts[hi_v] - ts[lo_v]
    alpha = np.where(span > 0, (q_v - ts[lo_v]) / np.where(span > 0, span, 1), 0.0)
    T0, T1 = T_world_cam[lo_v], T_world_cam[hi_v]
    quat = _slerp_xyzw(
        quat_xyzw_from_rotmat(T0[:, :3, :3]), quat_xyzw_from_rotmat(T1[:, :3, :3]), alpha
    )
    t = (1 - alpha)[:, None] * T0[:, :3, 3] + alpha[:, None] * T1[:, :3, 3]
    out[valid] = pose_from_quat_xyzw(t, quat)
    return out, valid


def skew(v: np.ndarray) -> np.ndarray:
    """(3, 3) cross-product matrix: ``skew(a) @ b == np.cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def skew_many(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (N, 3) vectors: :func:`skew` of each row."""
    v = np.asarray(v, dtype=np.float64)
    check_shape(v, (None, 3), "v")
    K = np.zeros((len(v), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return K


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the axis-angle vector ``phi`` (radians), Rodrigues' formula."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = float(np.linalg.norm(phi))
    K = skew(phi)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) of a rotation matrix, the inverse of :func:`so3_exp`."""
    R = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    theta = float(np.arccos(cos))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return 0.5 * w
    if np.pi - theta < 1e-4:  # near pi: take the axis from the symmetric part
        axis = np.sqrt(np.clip((np.diag(R) + 1) / 2, 0, None))
        k = int(np.argmax(axis))
        axis[k] = np.sqrt(max((R[k, k] + 1) / 2, 0))
        for j in range(3):
            if j != k:
                axis[j] = (R[k, j] + R[j, k]) / (4 * axis[k])
        if w @ axis < 0:
            axis = -axis
        return theta * axis / np.linalg.norm(axis)
    return theta / (2 * np.sin(theta)) * w


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform of a twist ``xi = (rho, phi)`` (translation part first).

    This is the exponential of the matrix Lie algebra, so ``se3_exp(xi) @ T`` is a
    left perturbation of ``T``.
    """
    xi = np.asarray(xi, dtype=np.float64)
    rho, phi = xi[:3], xi[3:]
    theta = float(np.linalg.norm(phi))
    K = skew(phi)
    if theta < 1e-8:
        V = np.eye(3) + 0.5 * K
    else:
        V = (
            np.eye(3)
            + (1 - np.cos(theta)) / theta**2 * K
            + (theta - np.sin(theta)) / theta**3 * K @ K
        )
    T = np.eye(4)
    T[:3, :3] = so3_exp(phi)
    T[:3, 3] = V @ rho
    return T


def se3_exp_many(xi: np.ndarray) -> np.ndarray:
    """(N, 4, 4) rigid transforms of (N, 6) twists: :func:`se3_exp` on each row at once.

    The pose graph moves every free node each step; one call per node in Python cost
    more than the step's linear algebra.
    """
    xi = np.asarray(xi, dtype=np.float64)
    check_shape(xi, (None, 6), "xi")
    rho, phi = xi[:, :3], xi[:, 3:]
    theta = np.linalg.norm(phi, axis=1)
    K = skew_many(phi)
    # The same small-angle forms, and the same order of operations, as the one-twist
    # functions (their rows agree to the bit).
    small = theta < 1e-8
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(t) / t)
    b = np.where(small, 0.5, (1 - np.cos(t)) / t**2)
    c = np.where(small, 0.0, (t - np.sin(t)) / t**3)
    eye = np.eye(3)
    R = eye + a[:, None, None] * K + (b[:, None, None] * K) @ K
    V = eye + b[:, None, None] * K + (c[:, None, None] * K) @ K
    T = np.tile(np.eye(4), (len(xi), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = (V @ rho[:, :, None])[..., 0]
    return T


def se3_log(T: np.ndarray) -> np.ndarray:
    """Twist (6,) ``(rho, phi)`` of a rigid transform, the inverse of :func:`se3_exp`."""
    T = np.asarray(T, dtype=np.float64)
    phi = so3_log(T[:3, :3])
    theta = float(np.linalg.norm(phi))
    K = skew(phi)
    if theta < 1e-8:
        V_inv = np.eye(3) - 0.5 * K
    else:
        half = theta / 2
        V_inv = np.eye(3) - 0.5 * K + (1 - half / np.tan(half)) / theta**2 * K @ K
    return np.concatenate([V_inv @ T[:3, 3], phi])


def se3_log_many(T: np.ndarray) -> np.ndarray:
    """(N, 6) :func:`se3_log` of (N, 4, 4) transforms, batched (the pose graph's edge
    errors, every step): the same formulas; the few rotations near pi (where the axis
    comes from the symmetric part) go through ``se3_log`` itself."""
    R = T[:, :3, :3]
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    theta = np.arccos(cos)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    small = theta < 1e-6
    scale = np.where(small, 0.5, theta / (2 * np.sin(np.where(small, 1.0, theta))))
    phi = scale[:, None] * w
    th = np.linalg.norm(phi, axis=1)
    K = skew_many(phi)
    tiny = th < 1e-8
    half = np.where(tiny, 1.0, th / 2)
    c = np.where(tiny, 0.0, (1 - half / np.tan(half)) / np.where(tiny, 1.0, th) ** 2)
    V_inv = np.eye(3) - 0.5 * K + c[:, None, None] * (K @ K)
    out = np.concatenate([(V_inv @ T[:, :3, 3:])[..., 0], phi], axis=1)
    for e in np.flatnonzero(np.pi - theta < 1e-4):
        out[e] = se3_log(T[e])
    return out


def adjoint_many(T: np.ndarray) -> np.ndarray:
    """(N, 6, 6) :func:`adjoint` of (N, 4, 4) transforms."""
    R, t = T[:, :3, :3], T[:, :3, 3]
    A = np.zeros((len(T), 6, 6))
    A[:, :3, :3] = R
    A[:, :3, 3:] = skew_many(t) @ R
    A[:, 3:, 3:] = R
    return A


def adjoint(T: np.ndarray) -> np.ndarray:
    """(6, 6) adjoint of a rigid transform for twists ``(rho, phi)``:
    ``T exp(xi) T^-1 = exp(Ad(T) xi)``."""
    R, t = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[:3, 3:] = skew(t) @ R
    A[3:, 3:] = R
    return A


@njit
def se3_exp_left(xi: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``se3_exp(xi) @ T`` for a (6,) twist and a (4, 4) transform: the same formulas as
    :func:`se3_exp` (Rodrigues; its V matrix), compiled for the loop."""
    phi0, phi1, phi2 = xi[3], xi[4], xi[5]
    theta = np.sqrt(phi0 * phi0 + phi1 * phi1 + phi2 * phi2)
    K = np.array([[0.0, -phi2, phi1], [phi2, 0.0, -phi0], [-phi1, phi0, 0.0]])
    K2 = K @ K
    eye = np.eye(3)
    if theta < 1e-8:
        R = eye + K + 0.5 * K2
        V = eye + 0.5 * K
    else:
        R = eye + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K2
        V = eye + (1 - np.cos(theta)) / theta**2 * K + (theta - np.sin(theta)) / theta**3 * K2
    E = np.eye(4)
    E[:3, :3] = R
    E[:3, 3] = V @ xi[:3]
    return E @ T


def _skew_torch(v: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) cross-product matrices of (B, 3) tensors."""
    import torch

    z = torch.zeros_like(v[:, 0])
    x, y, w = v[:, 0], v[:, 1], v[:, 2]
    return torch.stack(
        [torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)], -2
    )


def se3_exp_torch(xi: torch.Tensor) -> torch.Tensor:
    """(B, 4, 4) transforms of twists (B, 6) in torch, differentiable, for optimising
    poses by a left perturbation ``exp(xi) @ T0`` (mapping's keyframe refinement, neural
    tracking): :func:`se3_exp`'s formulas with Taylor series near zero, so the gradients
    stay finite there."""
    import torch  # here: the stages that use only numpy do not load torch

    rho, phi = xi[:, :3], xi[:, 3:]
    theta2 = (phi * phi).sum(-1, keepdim=True)[..., None]  # (B, 1, 1)
    theta = torch.sqrt(theta2 + 1e-24)
    K = _skew_torch(phi)
    K2 = K @ K
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp(min=1e-24))
    c = torch.where(
        small, 1 / 6 - theta2 / 120, (theta - torch.sin(theta)) / (theta2 * theta).clamp(min=1e-36)
    )
    eye = torch.eye(3, dtype=xi.dtype).expand_as(K)
    R = eye + a * K + b * K2
    V = eye + b * K + c * K2
    T = torch.zeros(xi.shape[0], 4, 4, dtype=xi.dtype)
    T[:, :3, :3] = R
    T[:, :3, 3] = (V @ rho[..., None])[..., 0]
    T[:, 3, 3] = 1
    return T


def orthonormalize_pose(T: np.ndarray) -> np.ndarray:
    """The nearest rigid transform to a (4, 4) matrix (rotation block projected onto SO(3)).

    Chains of products drift off SO(3) by rounding; a transform inverted by
    transposition then amplifies the drift each step, so poses that are composed
    repeatedly (tracking) are re-projected after each composition.
    """
    T = np.asarray(T, dtype=np.float64)
    u, _, vt = np.linalg.svd(T[:3, :3])
    R = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = T[:3, 3]
    return out


def orthonormalize_poses(T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) nearest rigid transforms: :func:`orthonormalize_pose` on each at once."""
    T = np.asarray(T, dtype=np.float64)
    check_shape(T, (None, 4, 4), "T")
    u, _, vt = np.linalg.svd(T[:, :3, :3])
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, -1] *= -1
    out = np.tile(np.eye(4), (len(T), 1, 1))
    out[:, :3, :3] = u @ vt
    out[:, :3, 3] = T[:, :3, 3]
    return out


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """(N,) rotation angles in degrees, [0, 180], of (N, 3, 3) rotation matrices."""
    check_shape(R, (None, 3, 3), "R")
    cos = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    axis = np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1
    )
    sin = np.linalg.norm(axis, axis=1) / 2.0
    return np.degrees(np.arctan2(sin, cos))
