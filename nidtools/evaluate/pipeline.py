"""``nid evaluate``: trajectory and reconstruction files -> :class:`EvaluationReport`."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from nidtools.camera import camera_from_config
from nidtools.config import Config
from nidtools.errors import EvaluationError
from nidtools.evaluate.reconstruction import evaluate_reconstruction
from nidtools.evaluate.report import EvaluationReport
from nidtools.evaluate.trajectory_metrics import check_trajectory_config, evaluate_trajectory
from nidtools.trajectory import read_trajectory

log = logging.getLogger(__name__)


def _camera(config: Config, frames: Path | None):
    camera = None
    if frames is not None:
        from nidtools.artifacts import FramesReader

        with FramesReader(frames) as reader:
            camera = reader.camera
    else:
        camera = camera_from_config(config.dataset)
    if camera is not None and camera.is_distorted:
        log.warning(
            "the intrinsics carry lens distortion; culling and rendering project with the "
            "pinhole model and ignore it"
        )
        camera = camera.undistorted()
    return camera


def run_evaluate(
    config: Config,
    estimates: Sequence[Path] = (),
    gt: Path | None = None,
    mesh: Path | None = None,
    gt_mesh: Path | None = None,
    gt_traj: Path | None = None,
    frames: Path | None = None,
) -> EvaluationReport:
    """Evaluate estimated trajectories against ``gt`` and/or ``mesh`` against ``gt_mesh``.

    Args:
        config: the resolved config; its ``evaluate`` section holds the conventions.
        estimates: estimated trajectory files (one result each, in order).
        gt: the ground-truth trajectory; required with ``estimates``.
        mesh, gt_mesh: reconstructed and ground-truth meshes (both or neither).
        gt_traj: ground-truth camera poses for culling and Depth L1 (any trajectory
            format, camera-to-world in the meshes' frame).
        frames: a ``frames.h5`` whose intrinsics culling and Depth L1 use.

    Raises:
        NidError: a file is missing or malformed, or no metric can be computed (the
            message names the file and the failing values).
    """
    cfg = config.evaluate
    estimates = [Path(e) for e in estimates]
    if estimates and gt is None:
        raise EvaluationError("estimated trajectories need a ground truth: give --gt")
    if gt is not None and not estimates:
        raise EvaluationError("--gt is given but no estimated trajectory to compare with it")
    if (mesh is None) != (gt_mesh is None):
        raise EvaluationError("reconstruction metrics need both --mesh and --gt-mesh")
    if mesh is None and (gt_traj is not None or frames is not None):
        raise EvaluationError("--gt-traj and --frames-file serve the mesh metrics: give --mesh too")
    if not estimates and mesh is None:
        raise EvaluationError("nothing to evaluate: give trajectories with --gt, or --mesh")
    report = EvaluationReport(config=config)
    if estimates:
        check_trajectory_config(cfg)
        assert gt is not None  # estimates without --gt were refused above
        gt_trajectory, gt_format = read_trajectory(Path(gt), cfg.format, "ground truth")
        report.gt, report.gt_format, report.gt_poses = str(gt), gt_format, len(gt_trajectory)
        names = [str(e) for e in estimates]
        for path, name in zip(estimates, names, strict=True):
            est, est_format = read_trajectory(path, cfg.format, "estimate")
            report.trajectories.append(
                evaluate_trajectory(est, gt_trajectory, cfg, name, est_format, gt_format)
            )
    if mesh is not None:
        assert gt_mesh is not None  # --mesh without --gt-mesh was refused above
        poses = None
        if gt_traj is not None:
            poses = read_trajectory(Path(gt_traj), cfg.format, "ground-truth poses")[0].T_world_cam
        camera = _camera(config, frames) if poses is not None else None
        report.reconstruction = evaluate_reconstruction(
            Path(mesh), Path(gt_mesh), cfg, poses, camera
        )
    return report
