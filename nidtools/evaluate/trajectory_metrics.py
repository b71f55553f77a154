"""Trajectory errors: ATE (absolute) and RPE (relative), with evo's definitions.

* **ATE** of pair ``k``: translational ``||t_gt_k - t_est_k||`` (metres) and rotational
  ``angle(R_gt_k^T R_est_k)`` (degrees) after alignment; evo's APE with
  ``PoseRelation.translation_part`` and ``rotation_angle_deg``.
* **RPE** of a pose pair ``(i, j)``: ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` with ground
  truth ``Q`` and aligned estimate ``P`` (the TUM RGB-D paper's definition, evo's
  ``RPE.rpe_base``); translational ``||t(E)||``, rotational ``angle(R(E))``. TUM's
  ``evaluate_rpe.py`` composes ``(P_i^-1 P_j)(Q_i^-1 Q_j)^-1`` instead: the same angle,
  but a translation that differs by about (rotation error) x (motion between the two
  poses): 5e-7 m of RMSE on a noisy fr1/rpy estimate, more with fast motion. Only the
  pairing of its ``--fixed_delta`` mode is taken from it (see :func:`rpe_pairs`).
* The angle of a rotation is that of its axis-angle form, in [0, 180] degrees; here
  from ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, accurate at 0 and 180 degrees
  (evo takes the norm of scipy's rotation vector: the same number).
* Statistics as evo's: RMSE ``sqrt(mean(e^2))``, mean, median, population std, min, max.

All poses are (N, 4, 4) camera-to-world (``T_world_cam``) float64; see
:mod:`nidtools.geometry`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from nidtools.config import EvaluateConfig
from nidtools.errors import ConfigError, EvaluationError
from nidtools.evaluate.alignment import Alignment, estimate_alignment
from nidtools.evaluate.matching import Matches, match_by_index, match_by_time
from nidtools.evaluate.motion_scale import (
    MotionScale,
    fit_body_rotation,
    is_body_rotation,
    motion_scale,
)
from nidtools.geometry import check_shape, rotation_angle_deg
from nidtools.trajectory import Trajectory

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ErrorStats:
    """Summary of a (N,) error array, in the unit of the errors."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    count: int

    @classmethod
    def of(cls, errors: np.ndarray) -> ErrorStats:
        e = np.asarray(errors, dtype=np.float64)
        if e.size == 0:
            raise ValueError("no errors to summarise")
        return cls(
            rmse=math.sqrt(float(np.mean(np.power(e, 2)))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            count=int(e.size),
        )

    def to_dict(self) -> dict:
        return {
            "rmse": self.rmse,
            "mean": self.mean,
            "median": self.median,
            "std": self.std,
            "min": self.min,
            "max": self.max,
        }


def absolute_errors(T_gt: np.ndarray, T_est: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair ATE of matched, aligned poses.

    Args:
        T_gt: (N, 4, 4) ground truth.
        T_est: (N, 4, 4) aligned estimate, pair by pair with ``T_gt``.

    Returns:
        ``(trans_m, rot_deg)``: (N,) translational errors in metres and rotational
        errors (angle of ``R_gt^T R_est``) in degrees.
    """
    check_shape(T_gt, (None, 4, 4), "T_gt")
    check_shape(T_est, (len(T_gt), 4, 4), "T_est")
    trans = np.linalg.norm(T_est[:, :3, 3] - T_gt[:, :3, 3], axis=1)
    rot = rotation_angle_deg(np.swapaxes(T_gt[:, :3, :3], 1, 2) @ T_est[:, :3, :3])
    return trans, rot


def _nearest_index(sorted_values: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Index of the nearest value in a non-decreasing array (the earlier one on a tie)."""
    n = len(sorted_values)
    k = np.clip(np.searchsorted(sorted_values, queries, side="left"), 1, max(n - 1, 1))
    lo = k - 1
    if n == 1:
        return np.zeros(len(queries), dtype=np.int64)
    upper = np.abs(sorted_values[k] - queries) < np.abs(queries - sorted_values[lo])
    return np.where(upper, k, lo).astype(np.int64)


def rpe_pairs(
    stamps_s: np.ndarray, delta: float, unit: str, pairs: str
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` of matched poses over which RPE is taken.

    * ``unit="f"`` (frames), as evo's ``filter_pairs_by_index``: ``consecutive`` gives
      ``(0, d), (d, 2d), ...``; ``all`` gives ``(i, i + d)`` for every ``i``.
    * ``unit="s"`` (seconds), TUM's ``evaluate_rpe.py --fixed_delta`` rule: the partner
      ``j`` of ``i`` is the pose whose stamp is nearest ``t_i + delta``, and a pair whose
      partner is the *last* pose is dropped (that is how the TUM tool avoids pairs that
      run past the end). ``all`` starts a pair at every pose (the TUM tool's pairs);
      ``consecutive`` chains them, each pair starting where the last one ended.

    Args:
        stamps_s: (N,) non-decreasing stamps of the matched poses (used for ``s``).
        delta: the step, a positive whole number of frames or seconds.
        unit: ``f`` or ``s``.
        pairs: ``consecutive`` or ``all``.

    Returns:
        ``(i, j)``: (P,) int64 arrays, possibly empty.
    """
    n = len(stamps_s)
    if unit == "f":
        d = int(delta)
        if pairs == "consecutive":
            ids = np.arange(0, n, d, dtype=np.int64)
            return ids[:-1], ids[1:]
        first = np.arange(max(n - d, 0), dtype=np.int64)
        return first, first + d
    t = np.asarray(stamps_s, dtype=np.float64)
    if n < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    partner = _nearest_index(t, t + delta)
    # Past the end the nearest pose is the last, whatever float64 makes of t + delta:
    # with delta 1e15 s, stamps 0.03 s apart rounded to ties and kept 80 bogus pairs.
    partner[t + delta >= t[-1]] = n - 1
    if pairs == "all":
        first = np.arange(n, dtype=np.int64)
        keep = partner != n - 1
        return first[keep], partner[keep]
    out_i, out_j = [], []
    i = 0
    while i < n - 1:  # one step per pair (every ~delta seconds), not per pose
        j = int(partner[i])
        if j <= i:  # a gap longer than 2 * delta after pose i: no partner ahead
            i += 1
            continue
        if j == n - 1:
            break
        out_i.append(i)
        out_j.append(j)
        i = j
    return np.asarray(out_i, dtype=np.int64), np.asarray(out_j, dtype=np.int64)


def relative_errors(
    T_gt: np.ndarray, T_est: np.ndarray, i: np.ndarray, j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair RPE ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``.

    Args:
        T_gt: (N, 4, 4) ground truth ``Q``.
        T_est: (N, 4, 4) aligned estimate ``P``, pair by pair with ``T_gt``.
        i, j: (P,) index pairs from :func:`rpe_pairs`.

    Returns:
        ``(trans_m, rot_deg)``: (P,) ``||t(E)||`` in metres and ``angle(R(E))`` in degrees.
    """

    def rel(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Ri_t = np.swapaxes(T[i, :3, :3], 1, 2)
        R = Ri_t @ T[j, :3, :3]
        t = (Ri_t @ (T[j, :3, 3] - T[i, :3, 3])[:, :, None])[:, :, 0]
        return R, t

    Rq, tq = rel(T_gt)
    Rp, tp = rel(T_est)
    Rq_t = np.swapaxes(Rq, 1, 2)
    trans = np.linalg.norm((Rq_t @ (tp - tq)[:, :, None])[:, :, 0], axis=1)
    return trans, rotation_angle_deg(Rq_t @ Rp)


@dataclass(frozen=True)
class RpeResult:
    """RPE statistics over ``pairs`` pose pairs."""

    trans_m: ErrorStats
    rot_deg: ErrorStats
    pairs: int

    def to_dict(self) -> dict:
        return {
            "pairs": self.pairs,
            "trans_m": self.trans_m.to_dict(),
            "rot_deg": self.rot_deg.to_dict(),
        }


@dataclass(frozen=True)
class TrajectoryResult:
    """Everything ``nid evaluate`` measured on one estimated trajectory.

    Attributes:
        name: the estimate's label (its path as given).
        format: the estimate's file format (``tum``, ``kitti``, ``replica``).
        matches: the pairs and their counts.
        alignment: the transform applied to the estimate.
        ate_trans_m, ate_rot_deg: ATE statistics, metres and degrees.
        rpe: RPE statistics, or ``None`` when no pair fits (``rpe_note`` says why).
        times_s: (K,) the pairs' ground-truth stamps (frame index when matched by index).
        positions_gt: (K, 3) ground-truth positions of the pairs, metres.
        positions_est: (K, 3) aligned estimated positions, metres.
        ate_errors_m: (K,) per-pair translational ATE, metres.
    """

    name: str
    format: str
    matches: Matches
    alignment: Alignment
    ate_trans_m: ErrorStats
    ate_rot_deg: ErrorStats
    rpe: RpeResult | None
    rpe_note: str
    times_s: np.ndarray
    positions_gt: np.ndarray
    positions_est: np.ndarray
    ate_errors_m: np.ndarray
    ate_rot_errors_deg: np.ndarray | None = None
    rotation_fit_deg: float | None = None
    """1-sigma uncertainty of the fitted rotation (:func:`rotation_fit_uncertainty_deg`)."""
    motion: MotionScale | None = None
    """Estimated against true motion over windows, and the drift per second
    (:mod:`nidtools.evaluate.motion_scale`); None on too few poses."""
    rotation_at_first_deg: float | None = None
    """Rotation ATE RMSE with the estimate aligned at its first pose instead (the
    orientations' own error, no fit on positions), for :attr:`rotation_turn_note`; None
    for the alignments that fit no rotation to positions."""
    body_rotation_deg: float | None = None
    """Angle of the constant rotation between the ground truth's body and the estimate's
    camera that was removed from the ground truth's orientations (``evaluate.body_rotation``),
    or None when none was."""

    @property
    def rotation_degenerate(self) -> bool:
        """The fit leaves the rotation free: the rotation ATE is not the tracker's error."""
        return self.rotation_fit_deg is not None and self.rotation_fit_deg > DEGENERATE_ROTATION_DEG

    @property
    def rotation_note(self) -> str:
        if not self.rotation_degenerate:
            return ""
        return (
            f"rotation ATE unreliable: the positions are nearly collinear, so the "
            f"{self.alignment.mode} fit leaves the roll about the path free (it pins the "
            f"angle to +-{self.rotation_fit_deg:.0f} deg only); read the RPE rotation, or use "
            "--align origin or none"
        )

    @property
    def rotation_turn_note(self) -> str:
        """Where the position fit's turn, not the tracker, makes the rotation ATE: it is
        large, and several times what the estimate's orientations show aligned at the first
        pose. Empty otherwise (and for the degenerate case, :attr:`rotation_note`)."""
        rot, first = self.ate_rot_deg.rmse, self.rotation_at_first_deg
        if self.rotation_degenerate or first is None or rot < LARGE_ROTATION_ATE_DEG:
            return ""
        if rot < TURN_RATIO * first:
            return ""
        return (
            f"the rotation ATE ({rot:.1f} deg) is mostly the {self.alignment.mode} fit's turn: "
            f"aligned at the first pose the orientations are off by {first:.1f} deg (RMSE); a "
            "fit on positions sets the turn poorly where the camera mostly rotates in place; "
            "read the RPE rotation, or use --align origin"
        )

    def to_dict(self) -> dict:
        alignment = self.alignment.to_dict()
        if self.rotation_fit_deg is not None:
            alignment["rotation_fit_deg"] = self.rotation_fit_deg
            alignment["degenerate"] = self.rotation_degenerate
            if self.rotation_degenerate:
                alignment["note"] = self.rotation_note
        return {
            "estimate": self.name,
            "format": self.format,
            "poses": self.matches.to_dict(),
            "alignment": alignment,
            "ate": {"trans_m": self.ate_trans_m.to_dict(), "rot_deg": self.ate_rot_deg.to_dict()},
            "rpe": self.rpe.to_dict() if self.rpe else None,
            **({"rpe_note": self.rpe_note} if self.rpe_note else {}),
            "motion": self.motion.to_dict() if self.motion else None,
            "body_rotation_deg": self.body_rotation_deg,
        }


#: A position fit leaves a rotation free beyond this (degrees): its rotation ATE misleads.
DEGENERATE_ROTATION_DEG = 5.0
#: A rotation ATE past this (degrees), at least TURN_RATIO times the rotation RMSE aligned
#: at the first pose, gets a note: the position fit's turn made it (fr1/rpy first 200:
#: 15.7 deg SE(3)-aligned, 2.6 deg at the first pose, 2.3 deg not aligned at all).
LARGE_ROTATION_ATE_DEG = 5.0
TURN_RATIO = 3.0


def rotation_fit_uncertainty_deg(
    positions_gt: np.ndarray, ate_rmse_m: float, mode: str
) -> float | None:
    """How well an SE(3)/Sim(3) fit on positions pins the rotation, degrees (1 sigma).

    The fit sees positions only: a rotation about the path's main axis moves points by
    their spread across that axis. With K pairs of residual RMS ``e`` and RMS spread
    ``s`` along the positions' second principal axis, the angle is known to about
    ``e / (s sqrt(K))`` rad. On a short, nearly straight path (covariance close to rank
    <= 1) that is tens of degrees, and the rotation ATE reads the free roll, not the
    tracker (fr1/xyz, 9 frames: 82.8 deg of ATE at 0.38 deg of RPE). ``None`` for
    alignments that do not fit a rotation to positions (``origin``, ``none``).
    """
    if mode not in ("se3", "sim3"):
        return None
    centred = positions_gt - positions_gt.mean(axis=0)
    k = len(centred)
    spread = np.linalg.svd(centred, compute_uv=False) / np.sqrt(max(k, 1))
    second = float(spread[1]) if len(spread) > 1 else 0.0
    if second <= 1e-12 or spread[0] <= 1e-12:
        return 180.0  # all on a line (or a point): a rotation is free
    sigma = np.degrees(max(ate_rmse_m, 1e-12) / (second * np.sqrt(k)))
    return float(min(sigma, 180.0))


def resolved_pairs(cfg: EvaluateConfig) -> str:
    """``consecutive`` or ``all``: the RPE pair rule ``cfg.pairs`` stands for."""
    if cfg.pairs != "auto":
        return cfg.pairs
    return "consecutive" if cfg.delta_unit == "f" else "all"


def check_trajectory_config(cfg: EvaluateConfig) -> None:
    """Refuse values no metric can use, naming the key.

    Raises:
        ConfigError: a negative tolerance, a delta that is not positive (or not a
            whole number of frames), an ``align_first`` below 1, a ratio outside [0, 1].
    """
    if cfg.max_diff_s < 0:
        raise ConfigError(f"evaluate.max_diff_s must be >= 0, got {cfg.max_diff_s}")
    if not cfg.delta > 0:
        raise ConfigError(f"evaluate.delta must be positive, got {cfg.delta}")
    if cfg.delta_unit == "f" and not float(cfg.delta).is_integer():
        raise ConfigError(
            f"evaluate.delta must be a whole number of frames with delta_unit f, got {cfg.delta}"
        )
    if cfg.align_first is not None and cfg.align_first < 1:
        raise ConfigError(f"evaluate.align_first must be >= 1 or null, got {cfg.align_first}")
    if not 0 <= cfg.min_match_ratio <= 1:
        raise ConfigError(f"evaluate.min_match_ratio must be in [0, 1], got {cfg.min_match_ratio}")


def evaluate_trajectory(
    est: Trajectory,
    gt: Trajectory,
    cfg: EvaluateConfig,
    name: str = "estimate",
    est_format: str = "tum",
    gt_format: str = "tum",
) -> TrajectoryResult:
    """Match, align and measure one estimate against the ground truth.

    Args:
        est: the estimate (``T_world_cam`` in its own world frame).
        gt: the ground truth.
        cfg: the conventions (``evaluate`` section of the config).
        name: the estimate's label in messages and results.
        est_format, gt_format: file formats; matrix formats (no timestamps) make
            ``match: auto`` pair by index and refuse ``match: time`` and seconds.

    Raises:
        EvaluationError: no pair, too few pairs to align, or timestamps needed where a
            file has none.
        ConfigError: see :func:`check_trajectory_config`.
    """
    check_trajectory_config(cfg)
    timed = est_format == "tum" and gt_format == "tum"
    mode = cfg.match if cfg.match != "auto" else ("time" if timed else "index")
    if not timed and (mode == "time" or cfg.delta_unit == "s"):
        what = "--match time" if mode == "time" else "--delta-unit s"
        untimed = " and ".join(
            f"{label} ({fmt})"
            for label, fmt in ((name, est_format), ("the ground truth", gt_format))
            if fmt != "tum"
        )
        raise EvaluationError(
            f"{what} needs timestamps, but {untimed} is a matrix file without them; "
            f"use --match index and --delta-unit f"
        )
    if mode == "time":
        m = match_by_time(est.timestamps_s, gt.timestamps_s, cfg.max_diff_s, cfg.offset_s, name)
    else:
        m = match_by_index(len(est), len(gt), name)
        if m.matched == 0:
            raise EvaluationError(f"{name}: no poses to pair by index")
    if m.match_ratio < cfg.min_match_ratio:
        log.warning(
            "%s: only %d of %d poses (%.1f%%) matched a ground-truth pose; the metrics "
            "cover only those",
            name,
            m.n_est - m.unmatched_estimate,
            m.n_est,
            100 * m.match_ratio,
        )
    T_est = est.T_world_cam[m.idx_est]
    T_gt = gt.T_world_cam[m.idx_gt]
    try:
        alignment = estimate_alignment(T_est, T_gt, cfg.align, cfg.align_first)
    except EvaluationError as exc:
        raise EvaluationError(f"{name}: {exc}") from None
    T_al = alignment.apply(T_est)
    trans, rot = absolute_errors(T_gt, T_al)
    body_deg = None
    if cfg.body_rotation != "none":
        R_cam_body = fit_body_rotation(T_gt, T_est, cfg.motion_window)
        T_body = T_gt.copy()  # positions untouched: the translation ATE is the same
        T_body[:, :3, :3] = T_gt[:, :3, :3] @ R_cam_body.T
        rot_body = absolute_errors(T_body, T_al)[1]
        if cfg.body_rotation == "fit" or is_body_rotation(R_cam_body, rot, rot_body):
            T_gt, rot = T_body, rot_body
            body_deg = float(rotation_angle_deg(R_cam_body[None])[0])

    at_first = None
    if alignment.mode in ("se3", "sim3"):
        T_first = estimate_alignment(T_est, T_gt, "origin", cfg.align_first).apply(T_est)
        at_first = float(np.sqrt(np.mean(absolute_errors(T_gt, T_first)[1] ** 2)))
    pairs = resolved_pairs(cfg)
    stamps = est.timestamps_s[m.idx_est]
    i, j = rpe_pairs(stamps, cfg.delta, cfg.delta_unit, pairs)
    rpe, note = None, ""
    if len(i):
        rt, rr = relative_errors(T_gt, T_al, i, j)
        rpe = RpeResult(ErrorStats.of(rt), ErrorStats.of(rr), len(i))
    else:
        note = (
            f"no RPE: {m.matched} matched poses give no pair {cfg.delta:g} {cfg.delta_unit} apart"
        )
        log.warning("%s: %s", name, note)
    drift = None
    if timed:  # the RPE over pairs 1 s apart, every pose a start (TUM's fixed_delta)
        i1, j1 = rpe_pairs(stamps, 1.0, "s", "all")
        if len(i1):
            dt = float(np.mean(stamps[j1] - stamps[i1]))
            dt_s, dr_deg = relative_errors(T_gt, T_al, i1, j1)
            drift = (float(np.sqrt(np.mean(dt_s**2))) / dt, float(np.sqrt(np.mean(dr_deg**2))) / dt)
    times = gt.timestamps_s[m.idx_gt]
    return TrajectoryResult(
        name=name,
        format=est_format,
        matches=m,
        alignment=alignment,
        ate_trans_m=ErrorStats.of(trans),
        ate_rot_deg=ErrorStats.of(rot),
        rpe=rpe,
        rpe_note=note,
        times_s=times,
        positions_gt=T_gt[:, :3, 3].copy(),
        positions_est=T_al[:, :3, 3].copy(),
        ate_errors_m=trans,
        ate_rot_errors_deg=rot,
        rotation_at_first_deg=at_first,
        rotation_fit_deg=rotation_fit_uncertainty_deg(
            T_gt[:, :3, 3], float(np.sqrt(np.mean(trans**2))), alignment.mode
        ),
        motion=motion_scale(T_gt, T_al, cfg.motion_window, drift),
        body_rotation_deg=body_deg,
    )
