"""How much an estimate moves against the ground truth: the diagnosis beside ATE and RPE.

ATE says how far a trajectory ends up from the truth, RPE how large its local errors
are; neither says *how* it errs. A tracker that over-rotates (every turn taken 1.2x
too far, as dense RGB-D alignment did on the Bonn sensor's static views) or that
over-scales its translation shows it plainly in two ratios over windows of ``k``
matched frames (pairs ``(i, i + k)`` for every ``i``):

* ``rot_ratio = sum angle(P_i^-1 P_{i+k}) / sum angle(Q_i^-1 Q_{i+k})``, estimate ``P``
  against ground truth ``Q``: 1 for a tracker that turns as far as the camera did,
  above 1 for one that over-rotates;
* ``trans_ratio``, the same with the translations' lengths ``||t(P_i^-1 P_{i+k})||``.

Both are invariant to the estimate's world frame and alignment, and the rotation ratio
also to a constant rotation between the ground truth's body and the camera (Bonn's
motion capture gives the markers' frame, about 174 degrees off the optical one). Noise
raises them where the windows hardly move (each window's error adds to its length), so
the mean true motion of a window is reported with them: read a ratio only when that is
well above the RPE. ``drift`` is the RPE over pairs one second apart (TUM's
``--fixed_delta 1`` pairs, every pose a start) per second: centimetres and degrees a
tracker wanders per second of recording.

Poses are (N, 4, 4) ``T_world_cam``, paired and in time order (see
:mod:`nidtools.evaluate.trajectory_metrics`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from nidtools.geometry import rotation_angle_deg


@dataclass(frozen=True)
class MotionScale:
    """The estimate's motion against the ground truth's (see the module docstring).

    Attributes:
        window_frames: ``k``, matched frames per window.
        windows: windows summed.
        rot_ratio: estimated over true rotation, summed over the windows.
        trans_ratio: estimated over true translation length, summed over the windows.
        gt_rot_deg: mean true rotation of a window, degrees.
        gt_trans_m: mean true translation of a window, metres.
        drift_trans_m_per_s: RMSE of the translational RPE over 1 s pairs, per second
            (None: the recording is shorter than a second, or has no timestamps).
        drift_rot_deg_per_s: the same for rotation, degrees per second.
    """

    window_frames: int
    windows: int
    rot_ratio: float
    trans_ratio: float
    gt_rot_deg: float
    gt_trans_m: float
    drift_trans_m_per_s: float | None = None
    drift_rot_deg_per_s: float | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _relative(T: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Angles (deg) and translation lengths (m) of ``T_i^-1 T_{i+k}`` for every ``i``."""
    Ri_t = np.swapaxes(T[:-k, :3, :3], 1, 2)
    R = Ri_t @ T[k:, :3, :3]
    t = (Ri_t @ (T[k:, :3, 3] - T[:-k, :3, 3])[:, :, None])[:, :, 0]
    return rotation_angle_deg(R), np.linalg.norm(t, axis=1)


def motion_scale(
    T_gt: np.ndarray,
    T_est: np.ndarray,
    window_frames: int,
    drift: tuple[float, float] | None = None,
) -> MotionScale | None:
    """The motion ratios of paired poses (``T_gt``, ``T_est``: (N, 4, 4), pair by pair);
    None when there are ``window_frames`` or fewer pairs, or the ground truth does not
    move over the windows.

    Args:
        drift: the RPE RMSE over 1 s pairs, ``(metres, degrees)``, to report with them.
    """
    k = int(window_frames)
    if k < 1 or len(T_gt) <= k:
        return None
    rot_gt, trans_gt = _relative(T_gt, k)
    rot_est, trans_est = _relative(T_est, k)
    if rot_gt.sum() <= 0 or trans_gt.sum() <= 0:
        return None
    return MotionScale(
        window_frames=k,
        windows=len(rot_gt),
        rot_ratio=float(rot_est.sum() / rot_gt.sum()),
        trans_ratio=float(trans_est.sum() / trans_gt.sum()),
        gt_rot_deg=float(rot_gt.mean()),
        gt_trans_m=float(trans_gt.mean()),
        drift_trans_m_per_s=None if drift is None else float(drift[0]),
        drift_rot_deg_per_s=None if drift is None else float(drift[1]),
    )


BODY_ROTATION_MIN_DEG = 30.0
"""``evaluate.body_rotation: auto`` takes a fitted rotation of at least this for a body
frame (Bonn's: 174 degrees): a drifting tracker's fit on synthetic sequences with an
optical-frame ground truth came out at 10-19 degrees."""

BODY_ROTATION_GAIN = 0.5
"""... and only if removing it at least halves the median rotation ATE (Bonn: 173.6 to
under 2 degrees; a tracker's own error is no constant rotation of its camera)."""


def is_body_rotation(
    R_cam_body: np.ndarray, rot_err_deg: np.ndarray, rot_err_fit_deg: np.ndarray
) -> bool:
    """Whether ``evaluate.body_rotation: auto`` removes the fitted ``R_cam_body`` (3, 3):
    large (:data:`BODY_ROTATION_MIN_DEG`) and explaining most of the orientation error
    (:data:`BODY_ROTATION_GAIN`), given the per-pose rotation ATE (deg) without and
    with it."""
    angle = float(rotation_angle_deg(R_cam_body[None])[0])
    if angle < BODY_ROTATION_MIN_DEG or not len(rot_err_deg):
        return False
    return bool(np.median(rot_err_fit_deg) < BODY_ROTATION_GAIN * np.median(rot_err_deg))


def fit_body_rotation(T_gt: np.ndarray, T_est: np.ndarray, window_frames: int) -> np.ndarray:
    """(3, 3) the constant rotation ``R_cam_body`` between the estimate's camera and the
    ground truth's body (``R_gt = R_world R_est R_cam_body``), from the rotation vectors
    of their motions over ``window_frames``-frame windows (Kabsch, as hand-eye
    calibration does: ``b = R_cam_body^T a``); the identity when there is too little
    motion to tell (fewer than three windows).

    A motion-capture system tracks its markers, whose frame may be turned far from the
    camera's optical frame (Bonn RGB-D Dynamic: 174 degrees); the orientation errors,
    relative poses and drift compare different frames until it is removed.
    """
    from nidtools.geometry import so3_log

    k = max(int(window_frames), 1)
    if len(T_gt) <= k + 2:
        return np.eye(3)
    Ri = np.swapaxes(T_est[:-k, :3, :3], 1, 2) @ T_est[k:, :3, :3]
    Qi = np.swapaxes(T_gt[:-k, :3, :3], 1, 2) @ T_gt[k:, :3, :3]
    a = np.stack([so3_log(R) for R in Ri])
    b = np.stack([so3_log(Q) for Q in Qi])
    if np.linalg.matrix_rank(a.T @ a, tol=1e-12) < 2:
        return np.eye(3)  # turns about one axis only: the rotation about it is free
    U, _, Vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    M = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T  # b ~ M a, M = R_cam_body^T
    return M.T
