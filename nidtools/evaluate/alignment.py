"""Aligning an estimated trajectory to the ground truth before measuring its error.

An estimate lives in its own world frame (usually its first camera), so its poses
are compared after a transform ``x -> scale * R @ x + t`` from the estimate's world
into the ground truth's. The least-squares fit is Umeyama's (IEEE PAMI 1991), the
closed form that Horn's quaternion method also gives, on the camera *positions*
only, exactly as evo's ``geometry.umeyama_alignment`` and ``PosePath3D.align``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from nidtools.errors import EvaluationError
from nidtools.geometry import check_shape, invert_pose

log = logging.getLogger(__name__)

ALIGN_MODES = ("se3", "sim3", "origin", "none")


@dataclass(frozen=True)
class Alignment:
    """The similarity ``x_gt = scale * rotation @ x_est + translation``.

    Attributes:
        rotation: (3, 3) float64, estimate world -> ground-truth world.
        translation: (3,) float64 metres.
        scale: 1.0 except for ``sim3``.
        mode: ``se3``, ``sim3``, ``origin`` or ``none``.
        poses_used: how many matched poses the fit used (0 for ``none``, 1 for ``origin``).
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    mode: str
    poses_used: int

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) similarity matrix ``[[scale * R, t], [0, 1]]``."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.rotation
        T[:3, 3] = self.translation
        return T

    def apply(self, T_world_cam: np.ndarray) -> np.ndarray:
        """Aligned (N, 4, 4) camera-to-world poses of the (N, 4, 4) estimate.

        Rotations become ``R @ R_i`` and positions ``scale * R @ t_i + t``: the scale
        acts on positions only, so the result stays a rigid pose (as evo's ``scale``
        then ``transform``).
        """
        check_shape(T_world_cam, (None, 4, 4), "T_world_cam")
        out = np.array(T_world_cam, dtype=np.float64, copy=True)
        out[:, :3, :3] = self.rotation @ out[:, :3, :3]
        out[:, :3, 3] = self.scale * (out[:, :3, 3] @ self.rotation.T) + self.translation
        return out

    def to_dict(self) -> dict:
        return {
            "mode": self.mode,
            "poses_used": self.poses_used,
            "rotation": self.rotation.tolist(),
            "translation_m": self.translation.tolist(),
            "scale": float(self.scale),
        }


def umeyama(
    src_xyz: np.ndarray, dst_xyz: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity taking ``src`` onto ``dst`` (Umeyama 1991, eqs. 34-43).

    Minimises ``sum ||dst_i - (c * R @ src_i + t)||^2`` over rotations ``R`` (det +1),
    translations ``t`` and, with ``with_scale``, the scale ``c`` (else ``c = 1``).
    Numerically the same as evo's ``umeyama_alignment`` (which loops over points).

    Args:
        src_xyz: (N, 3) points, e.g. estimated camera positions.
        dst_xyz: (N, 3) corresponding points, e.g. ground-truth positions.
        with_scale: fit the scale too (Sim(3)); else SE(3).

    Returns:
        ``(R, t, c)``: (3, 3) rotation, (3,) translation, scale.

    Raises:
        EvaluationError: fewer than 3 points, or a covariance of rank below 2 (evo's
            test: fewer than two singular values above machine epsilon), as when all
            points coincide. Points on a line pass that test by rounding noise, as in
            evo: positions still align, but the rotation about the line is arbitrary,
            which is warned about (rotational errors then mean nothing).
    """
    check_shape(src_xyz, (None, 3), "src_xyz")
    check_shape(dst_xyz, (len(src_xyz), 3), "dst_xyz")
    x = np.asarray(src_xyz, dtype=np.float64)
    y = np.asarray(dst_xyz, dtype=np.float64)
    n = len(x)
    if n < 3:
        raise EvaluationError(
            f"cannot fit an alignment to {n} matched pose(s): it needs at least 3 "
            f"(use --align origin or --align none)"
        )
    mean_x, mean_y = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mean_x, y - mean_y
    sigma_x = np.linalg.norm(xc) ** 2 / n
    cov = yc.T @ xc / n
    u, d, vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < 2:
        raise EvaluationError(
            f"cannot fit an alignment: the {n} matched positions are (nearly) collinear or "
            f"coincident (covariance singular values {', '.join(f'{v:.3g}' for v in d)}); "
            f"use --align origin or --align none"
        )
    if d[1] <= 1e-10 * d[0]:
        log.warning(
            "the %d matched positions lie on a line: the alignment's rotation about it is "
            "undetermined, so rotational errors are meaningless (use --align origin)",
            n,
        )
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[2, 2] = -1.0  # a rotation, not a reflection (Kabsch)
    R = u @ s @ vt
    c = float(np.trace(np.diag(d) @ s) / sigma_x) if with_scale else 1.0
    t = mean_y - c * (R @ mean_x)
    return R, t, c


def estimate_alignment(
    T_est: np.ndarray, T_gt: np.ndarray, mode: str, first_n: int | None = None
) -> Alignment:
    """The alignment of matched estimate poses onto ground-truth poses.

    Args:
        T_est: (N, 4, 4) estimated camera-to-world poses, matched to ``T_gt``.
        T_gt: (N, 4, 4) ground-truth camera-to-world poses.
        mode: ``se3`` / ``sim3`` (Umeyama on positions), ``origin`` (the first poses
            made equal: ``T_gt[0] @ inv(T_est[0])``, evo's ``align_origin``) or
            ``none`` (identity).
        first_n: fit ``se3``/``sim3`` on the first ``first_n`` pairs only (evo's
            ``n_to_align``); ``None`` or more than N uses all.

    Raises:
        EvaluationError: the fit is impossible (see :func:`umeyama`).
    """
    check_shape(T_est, (None, 4, 4), "T_est")
    check_shape(T_gt, (len(T_est), 4, 4), "T_gt")
    if mode == "none":
        return Alignment(np.eye(3), np.zeros(3), 1.0, mode, 0)
    if mode == "origin":
        T = T_gt[0] @ invert_pose(T_est[0])
        return Alignment(T[:3, :3].copy(), T[:3, 3].copy(), 1.0, mode, 1)
    if mode not in ("se3", "sim3"):
        raise ValueError(f"unknown alignment mode {mode!r}; one of {ALIGN_MODES}")
    n = len(T_est) if first_n is None else min(int(first_n), len(T_est))
    R, t, c = umeyama(T_est[:n, :3, 3], T_gt[:n, :3, 3], with_scale=mode == "sim3")
    return Alignment(R, t, c, mode, n)
