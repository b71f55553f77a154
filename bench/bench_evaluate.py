"""Benchmark ``nid evaluate``: a 10,000-pose trajectory end to end, file reading included.

Writes a 10,000-pose ground truth and a noisy, drifting, re-framed 10,000-pose estimate
(TUM format) to a temporary folder, then times ``run_evaluate`` (read both files,
match, align, ATE and RPE) with SE(3) and with Sim(3) alignment, best of ``--repeat``
runs; the whole ``nid evaluate`` command in a fresh process (interpreter start and
imports included); the plot; and, with ``--evo``, evo's Python API on the same files.

    python bench/bench_evaluate.py                 # 10,000 poses
    python bench/bench_evaluate.py --poses 50000 --evo
    python bench/bench_evaluate.py --mesh ../shared/data/replica/office0_mesh.ply
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _trajectories(folder: Path, n: int) -> tuple[Path, Path]:
    from scipy.spatial.transform import Rotation

    from nidtools.geometry import pose_from_quat_xyzw
    from nidtools.trajectory import Trajectory, write_tum_trajectory

    rng = np.random.default_rng(0)
    t = np.arange(n) / 30.0
    xyz = np.stack([np.cos(0.05 * t), np.sin(0.07 * t), 0.3 * np.sin(0.02 * t)], axis=1)
    rot = Rotation.from_euler("zyx", np.stack([0.05 * t, 0.3 * np.sin(t), 0.1 * np.cos(t)], 1))
    gt = Trajectory(1e9 + t, pose_from_quat_xyzw(xyz, rot.as_quat()))
    G = pose_from_quat_xyzw(np.array([1.0, -2.0, 0.5]), Rotation.random(random_state=1).as_quat())
    T = G @ gt.T_world_cam
    T[:, :3, 3] += np.cumsum(rng.normal(0, 0.001, (n, 3)), axis=0) + rng.normal(0, 0.01, (n, 3))
    est = Trajectory(gt.timestamps_s + rng.uniform(-0.005, 0.005, n), T)
    write_tum_trajectory(folder / "gt.txt", gt)
    write_tum_trajectory(folder / "est.txt", est)
    return folder / "gt.txt", folder / "est.txt"


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _evo_ate_rpe(gt: Path, est: Path) -> tuple[float, float]:
    """ATE and RPE RMSE (m) through evo's Python API, as ``evo_ape/evo_rpe tum --align``
    compute them (the tests check nid evaluate equals evo; this only times evo)."""
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt))
    traj = file_interface.read_tum_trajectory_file(str(est))
    ref, traj = sync.associate_trajectories(ref, traj, max_diff=0.02)
    traj.align(ref)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, traj))
    rpe = metrics.RPE(
        metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames
    )
    rpe.process_data((ref, traj))
    return ape.get_statistic(metrics.StatisticsType.rmse), rpe.get_statistic(
        metrics.StatisticsType.rmse
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--poses", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--evo", action="store_true", help="also time evo on the same files")
    ap.add_argument("--mesh", type=Path, help="also time the mesh metrics of MESH vs itself")
    args = ap.parse_args()

    from nidtools.config import resolve_config
    from nidtools.evaluate import run_evaluate

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        gt, est = _trajectories(folder, args.poses)
        print(f"{args.poses} poses (TUM files), best of {args.repeat}:")
        for align in ("se3", "sim3"):
            cfg = resolve_config(flags={"evaluate.align": align})
            sec, report = _best(lambda cfg=cfg: run_evaluate(cfg, [est], gt), args.repeat)
            r = report.trajectories[0]
            print(
                f"  {align}: {sec * 1000:7.1f} ms end to end (read, match, align, ATE, RPE); "
                f"{r.matches.matched} pairs, ATE RMSE {100 * r.ate_trans_m.rmse:.2f} cm"
            )
        sec, _ = _best(lambda: report.plot(folder / "p.png"), 1)
        print(f"  plot: {sec * 1000:7.1f} ms")
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "nidtools.cli.main",
                "evaluate",
                str(est),
                "--gt",
                str(gt),
                "-q",
            ],
            cwd=REPO,
            check=True,
        )
        print(f"  `nid evaluate` in a fresh process: {(time.perf_counter() - t0) * 1000:7.1f} ms")
        if args.evo:
            # Timed as nid's se3 row is (best of --repeat, files read each time), so the
            # ratio compares like with like, in this run.
            se3 = resolve_config(flags={"evaluate.align": "se3"})
            ours, _ = _best(lambda: run_evaluate(se3, [est], gt), args.repeat)
            sec, _ = _best(lambda: _evo_ate_rpe(gt, est), args.repeat)
            print(
                f"  evo (same metrics, Python API): {sec * 1000:7.1f} ms, best of {args.repeat}; "
                f"nid / evo {ours / sec:.2f}x (nid's se3 timed again beside it)"
            )
        if args.mesh:
            cfg = resolve_config()
            sec, rep = _best(lambda: run_evaluate(cfg, mesh=args.mesh, gt_mesh=args.mesh), 1)
            print(
                f"  mesh metrics, {cfg.evaluate.samples} samples per mesh: {sec * 1000:7.1f} ms "
                f"(accuracy {rep.reconstruction.accuracy_cm:.3f} cm)"
            )
            _render(args.mesh)


def _render(mesh_path: Path) -> None:
    import trimesh

    from nidtools.camera import CAMERA_PRESETS
    from nidtools.evaluate.render import render_depth

    mesh = trimesh.load(mesh_path, force="mesh", process=False)
    cam = CAMERA_PRESETS["replica"]
    T = np.eye(4)
    T[:3, 3] = mesh.bounds.mean(axis=0)
    sec, d = _best(
        lambda: render_depth(mesh.vertices, mesh.faces, T, cam.K, cam.width, cam.height), 3
    )
    print(
        f"  depth render, {len(mesh.faces)} faces at {cam.width}x{cam.height}: "
        f"{sec * 1000:7.1f} ms ({100 * (d > 0).mean():.0f}% of pixels covered)"
    )


if __name__ == "__main__":
    main()
