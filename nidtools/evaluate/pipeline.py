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


def read_ground_truth(path: Path, fmt: str = "auto", what: str = "ground truth"):
    """A ground truth from a trajectory file (TUM, KITTI, Replica), a ``frames.h5`` (the
    ground truth it carries: the dataset file's rows, else the frames' poses) or a run
    folder (its ``groundtruth.txt``, else its ``frames.h5``, else the frames file its
    ``ckpt.pt`` was made from); returns ``(trajectory, format)``.

    Raises:
        EvaluationError: a folder or frames file without a ground truth.
        DatasetError: a malformed trajectory file.
    """
    import h5py

    path = find_ground_truth(Path(path), what)
    if path.is_file() and h5py.is_hdf5(path):
        from nidtools.artifacts import FramesReader

        with FramesReader(path) as reader:
            trajectory = reader.ground_truth()
        if trajectory is None:
            raise EvaluationError(f"{what} {path}: these frames carry no ground-truth pose")
        return trajectory, "tum"
    return read_trajectory(path, fmt, what)


def find_ground_truth(path: Path, what: str = "ground truth") -> Path:
    """``path``, or for a run folder the file in it that holds its ground truth."""
    if not path.is_dir():
        return path
    found = _ground_truth_in_run(path)
    if found is None:
        raise EvaluationError(
            f"{what} {path}: the folder has no groundtruth.txt, no frames.h5 and no "
            "ckpt.pt whose frames file is still there; give a ground-truth file"
        )
    return found


def _ground_truth_in_run(run: Path) -> Path | None:
    for name in ("groundtruth.txt", "frames.h5"):
        if (run / name).is_file():
            return run / name
    if (run / "ckpt.pt").is_file():
        from nidtools.slam.run.checkpoint import SlamCheckpoint

        return SlamCheckpoint(run / "ckpt.pt").frames_path()
    return None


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
        gt: the ground truth (:func:`read_ground_truth`: a trajectory file, a
            ``frames.h5`` or a run folder); required with ``estimates``.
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
        gt = find_ground_truth(Path(gt))
        gt_trajectory, gt_format = read_ground_truth(gt, cfg.format, "ground truth")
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
            poses = read_ground_truth(Path(gt_traj), cfg.format, "ground-truth poses")[
                0
            ].T_world_cam
        camera = _camera(config, frames) if poses is not None else None
        report.reconstruction = evaluate_reconstruction(
            Path(mesh), Path(gt_mesh), cfg, poses, camera
        )
    return report
