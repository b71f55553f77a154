"""The same metrics through evo's Python API: the reference ``nid evaluate`` must equal.

evo's trajectories take ``wxyz`` quaternions; nidtools' are ``xyzw``. The conversion
happens here, at that edge, and nowhere else (evo's TUM reader does its own).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _stats(metric, data) -> dict:
    metric.process_data(data)
    s = metric.get_all_statistics()
    return {k: float(s[k]) for k in ("rmse", "mean", "median", "std", "min", "max")}


def evo_from_poses(T_world_cam: np.ndarray, stamps: np.ndarray | None = None):
    """An evo trajectory of (N, 4, 4) poses, built from xyz and ``wxyz`` quaternions."""
    from evo.core.trajectory import PosePath3D, PoseTrajectory3D

    from nidtools.geometry import quat_xyzw_from_rotmat

    xyz = T_world_cam[:, :3, 3]
    wxyz = np.roll(quat_xyzw_from_rotmat(T_world_cam[:, :3, :3]), 1, axis=1)
    if stamps is None:
        return PosePath3D(positions_xyz=xyz, orientations_quat_wxyz=wxyz)
    return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=wxyz, timestamps=stamps)


def evo_metrics(
    ref,
    est,
    *,
    max_diff: float | None = 0.02,
    offset: float = 0.0,
    align: str = "se3",
    align_first: int | None = None,
    delta: int = 1,
    all_pairs: bool = False,
) -> dict:
    """ATE and RPE statistics as evo computes them (``evo_ape``/``evo_rpe`` semantics).

    Args:
        ref, est: file paths (TUM format, read by evo) or evo trajectory objects.
        max_diff: evo's ``--t_max_diff``; ``None`` skips the association (same length).
        offset: evo's ``--t_offset`` of the estimate.
        align: ``se3`` (``--align``), ``sim3`` (``--align --correct_scale``),
            ``origin`` (``--align_origin``) or ``none``.
        align_first: ``--n_to_align``.
        delta, all_pairs: RPE in frames (``--delta``, ``--all_pairs``).
    """
    from evo.core import metrics, sync
    from evo.core.metrics import PoseRelation, Unit
    from evo.tools import file_interface

    if isinstance(ref, (str, Path)):
        ref = file_interface.read_tum_trajectory_file(str(ref))
    if isinstance(est, (str, Path)):
        est = file_interface.read_tum_trajectory_file(str(est))
    if max_diff is not None:
        ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff, offset_2=offset)
    if align in ("se3", "sim3"):
        est.align(ref, correct_scale=align == "sim3", n=-1 if align_first is None else align_first)
    elif align == "origin":
        est.align_origin(ref)
    data = (ref, est)
    out = {
        "matched": ref.num_poses,
        "ate_trans_m": _stats(metrics.APE(PoseRelation.translation_part), data),
        "ate_rot_deg": _stats(metrics.APE(PoseRelation.rotation_angle_deg), data),
    }
    for key, relation in (
        ("rpe_trans_m", PoseRelation.translation_part),
        ("rpe_rot_deg", PoseRelation.rotation_angle_deg),
    ):
        rpe = metrics.RPE(relation, delta=delta, delta_unit=Unit.frames, all_pairs=all_pairs)
        out[key] = _stats(rpe, data)
    return out


def ours_as_evo_dict(result) -> dict:
    """A :class:`TrajectoryResult` in the shape of :func:`evo_metrics`' output."""
    return {
        "matched": result.matches.matched,
        "ate_trans_m": result.ate_trans_m.to_dict(),
        "ate_rot_deg": result.ate_rot_deg.to_dict(),
        "rpe_trans_m": result.rpe.trans_m.to_dict(),
        "rpe_rot_deg": result.rpe.rot_deg.to_dict(),
    }


def max_abs_difference(ours: dict, evo: dict) -> float:
    """Largest |ours - evo| over every statistic (the match counts must be equal)."""
    assert ours["matched"] == evo["matched"], (ours["matched"], evo["matched"])
    return max(
        abs(ours[group][stat] - evo[group][stat])
        for group in ("ate_trans_m", "ate_rot_deg", "rpe_trans_m", "rpe_rot_deg")
        for stat in ("rmse", "mean", "median", "std", "min", "max")
    )
