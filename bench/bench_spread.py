"""ATE over several start frames: how a change moves a sequence's accuracy, not one run's luck.

    python bench/bench_spread.py run/crowd/frames.h5 --starts 10
    python bench/bench_spread.py A/frames.h5 B/frames.h5 --baseline HEAD~1
    python bench/bench_spread.py A/frames.h5 --set slam.graph.edges=3 --against-defaults

A crowd's trajectory error is not a smooth function of the code. Which loop edges pass
their gates, and when a keyframe is made, flip on tiny differences, and the run lands in
one of a few outcomes: on fr1/rpy from 600 with three people pasted in, the same code
gave 2.18-2.27 cm ATE from five start frames and 3.15-3.86 cm from the other five
(2026-12-22). Moving a weight by 0.1% rarely flips such a decision (2.27-2.36 cm over
five runs), so a change judged on one run, or on runs perturbed that little, is judged
on which outcome the one start happens to give. Starting the same recording a few
frames later (the first ``k`` frames dropped, ``k = 0 .. --starts - 1``) samples those
outcomes as a user's own recordings would.

Each run is tracking only (``slam.mapping.iters=0``: tracking never reads the map, so
the poses are those of a full run), one thread, in a process of its own, ``--jobs`` at a
time (no timing is taken). ATE is the RMSE against the ground-truth poses the frames
file carries (the ones ``nid preprocess`` matched to each frame), se3-aligned as ``nid
evaluate``'s default: within a few hundredths of a millimetre of ``nid evaluate``
against the sequence's ``groundtruth.txt`` (2.268 against 2.271 cm on the crowd from
600), which matches by time. With ``--baseline REV`` the old code runs the same starts
and each start's difference is printed, with how many starts each side won; with
``--against-defaults`` the baseline is this code without the ``--set`` overrides (a
setting judged against the defaults).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import add_baseline_option, checkout, child_json


def child(frames_path: Path, start: int, overrides: list[str]) -> None:
    """Track ``frames_path`` from frame ``start`` with this process's nidtools; print
    JSON (ATE in cm, frames lost, keyframes, a digest of the poses)."""
    import numpy as np

    from nidtools.artifacts.frames import FramesReader
    from nidtools.config import resolve_config
    from nidtools.evaluate.alignment import estimate_alignment
    from nidtools.evaluate.trajectory_metrics import absolute_errors
    from nidtools.slam.run.plan import frames_presets
    from nidtools.slam.system import SlamSystem
    from nidtools.threads import limit_threads

    limit_threads(1)
    cfg = resolve_config(
        frames_presets(frames_path),
        overrides=[*overrides, "slam.mapping.iters=0", "slam.threads=1"],
    )
    gt, lost = {}, 0
    with FramesReader(frames_path) as reader:
        cam = reader.camera.undistorted() if reader.camera.is_distorted else reader.camera
        system = SlamSystem(cam, cfg.slam)
        try:
            for i in range(start, len(reader)):
                frame = reader[i]
                if frame.T_world_cam is None:
                    sys.exit(f"{frames_path}: frame {frame.index} has no ground-truth pose")
                gt[frame.index] = frame.T_world_cam
                lost += bool(system.process(frame).lost)
            system.finish_tracking()
        finally:
            system.close()
    poses = system.poses
    idx = sorted(i for i in poses if i in gt)
    T_est = np.stack([poses[i] for i in idx]).astype(np.float64)
    T_gt = np.stack([gt[i] for i in idx]).astype(np.float64)
    aligned = estimate_alignment(T_est, T_gt, "se3").apply(T_est)
    trans_m, _ = absolute_errors(T_gt, aligned)
    print(
        json.dumps(
            {
                "ate_cm": 100 * float(np.sqrt(np.mean(trans_m**2))),
                "lost": lost,
                "keyframes": len(system.keyframes),
                "md5": hashlib.md5(T_est.tobytes()).hexdigest()[:10],
            }
        )
    )


def _runs(frames: list[Path], starts: int, sets: list[str], code: Path | None, jobs: int):
    """{(frames, start): child result} for one checkout (None: this one)."""
    tasks = [(f, k) for f in frames for k in range(starts)]

    def one(task):
        f, k = task
        argv = [__file__, "--child", str(f), "--start", str(k)]
        for s in sets:
            argv += ["--set", s]
        return task, child_json(argv, code)

    with ThreadPoolExecutor(max(jobs, 1)) as pool:
        return dict(pool.map(one, tasks))


def _summary(values: list[float]) -> str:
    return (
        f"mean {statistics.fmean(values):.3f}  median {statistics.median(values):.3f}  "
        f"range {min(values):.3f}-{max(values):.3f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("frames", nargs="*", type=Path, help="frames.h5 files with ground truth")
    ap.add_argument("--starts", type=int, default=10, help="start frames 0 .. N-1 (default 10)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (default 2)")
    add_baseline_option(ap)
    ap.add_argument(
        "--against-defaults",
        action="store_true",
        help="compare with this code's defaults: the baseline runs without the --set overrides",
    )
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--start", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.start, args.set)
        return
    if not args.frames:
        ap.error("give at least one frames.h5 (nid preprocess of a sequence with ground truth)")
    for f in args.frames:
        if not f.is_file():
            ap.error(f"{f}: no such frames file")
    if args.baseline and args.against_defaults:
        ap.error("--baseline REV or --against-defaults, not both")
    if args.against_defaults and not args.set:
        ap.error("--against-defaults compares the --set overrides with the defaults: give --set")
    new = _runs(args.frames, args.starts, args.set, None, args.jobs)
    old, base_name = None, args.baseline
    if args.baseline:
        old = _runs(args.frames, args.starts, args.set, checkout(args.baseline), args.jobs)
    elif args.against_defaults:
        old, base_name = _runs(args.frames, args.starts, [], None, args.jobs), "defaults"
    sets = f", {' '.join(args.set)}" if args.set else ""
    print(f"tracking only, one thread a run, starts 0-{args.starts - 1}{sets}")
    for f in args.frames:
        print(f"\n{f}")
        head = "start   ATE (cm)  lost  keyframes"
        print(head + ("   baseline  lost   diff" if old else ""))
        for k in range(args.starts):
            r = new[(f, k)]
            line = f"{k:5d}  {r['ate_cm']:9.3f}  {r['lost']:4d}  {r['keyframes']:9d}"
            if old:
                o = old[(f, k)]
                same = " (same poses)" if o["md5"] == r["md5"] else ""
                line += (
                    f"  {o['ate_cm']:9.3f}  {o['lost']:4d}  {r['ate_cm'] - o['ate_cm']:+.3f}{same}"
                )
            print(line)
        values = [new[(f, k)]["ate_cm"] for k in range(args.starts)]
        lost = sum(new[(f, k)]["lost"] for k in range(args.starts))
        print(f"  this code: {_summary(values)}  lost {lost}")
        if old:
            base = [old[(f, k)]["ate_cm"] for k in range(args.starts)]
            lost_old = sum(old[(f, k)]["lost"] for k in range(args.starts))
            better = sum(v < b for v, b in zip(values, base, strict=True))
            worse = sum(v > b for v, b in zip(values, base, strict=True))
            print(f"  {base_name}: {_summary(base)}  lost {lost_old}")
            print(f"  better on {better}, worse on {worse} of {args.starts} starts")


if __name__ == "__main__":
    main()
