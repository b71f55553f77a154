"""Tracking with frames dropped, the same every run: a realtime run's drops replayed.

    python bench/bench_drops.py FRAMES...                       # every 2nd and 3rd frame
    python bench/bench_drops.py FRAMES --log run/rt/log.jsonl   # the frames a realtime run tracked
    python bench/bench_drops.py FRAMES --stride 1 3 --set slam.tracking.wide_levels=0

At ``--pace realtime`` which frames are dropped depends on this machine's speed at that
moment, so a tracking change measured there is noise-bound: the same code on fr1/rpy ends
anywhere from 1.7 to 100+ cm run to run. This bench runs ``slam.pace: realtime`` with the
frames to track fixed in advance (:class:`nidtools.slam.run.pace.FrameChoice`): every n-th
frame (``--stride``), or those a realtime run's ``log.jsonl`` says it tracked (``--log``,
for the first FRAMES; that run's own ATE is reproduced bit for bit by the same code). The
default tracking never reads the map, so the poses do not depend on how far mapping got.
Stride 1 is the offline run's trajectory.

Per run it prints frames tracked, keyframes, lost (of them recovered), ATE RMSE (cm,
``nid evaluate`` defaults, lost frames' guesses included) and RPE's rotation RMSE (deg,
pose to next pose, no alignment): a lost frame is held still, which on a turn about the
camera, as fr1/rpy's, scores well on translation ATE but not on rotation, so read both.
No bars: it compares code and settings (``--set``, or this script run in two checkouts).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import nid


def _taken(log: Path) -> list[int]:
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    return [r["frame"] for r in rows if "frame" in r and not r.get("skipped")]


def _run(frames: Path, taken: list[int], overrides: list[str], out: Path) -> dict:
    from nidtools.config import resolve_config
    from nidtools.slam import run_slam
    from nidtools.slam.run.pace import FrameChoice
    from nidtools.slam.run.plan import frames_presets

    cfg = resolve_config(frames_presets(frames), overrides=["slam.pace=realtime", *overrides])
    summary = run_slam(frames, out, cfg, progress=False, frame_choice=FrameChoice(taken))
    metrics = out / "metrics.json"
    nid("evaluate", out / "traj.txt", "--gt", out / "groundtruth.txt", "-o", metrics, "-q")
    traj = json.loads(metrics.read_text())["trajectories"][0]
    ate = traj["ate"]["trans_m"]["rmse"]
    return {
        "tracked": summary.tracked,
        "keyframes": summary.keyframes,
        "lost": summary.lost,
        "recovered": summary.recovered,
        "ate_cm": 100 * ate,
        "rpe_deg": traj["rpe"]["rot_deg"]["rmse"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("frames", nargs="+", type=Path, help="frames.h5 files (with ground truth)")
    ap.add_argument("--stride", type=int, nargs="*", default=[2, 3], help="track every n-th")
    ap.add_argument("--log", type=Path, nargs="*", default=[], help="realtime runs' log.jsonl")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    from nidtools.artifacts.frames import FramesReader
    from nidtools.slam.mapping.map_process import start_early

    start_early(2)
    print(f"{'sequence':<28} {'frames':<30} tracked  kf  lost (rec)  ATE cm  RPE deg", flush=True)
    for i, frames in enumerate(args.frames):
        with FramesReader(frames) as reader:
            n = len(reader)
        patterns = [(f"every {s}", list(range(0, n, s))) for s in args.stride]
        if i == 0:
            patterns += [(f"as {log.parent.name}", _taken(log)) for log in args.log]
        for name, taken in patterns:
            with tempfile.TemporaryDirectory() as tmp:
                r = _run(frames, taken, args.overrides, Path(tmp) / "run")
            print(
                f"{frames.parent.parent.name:<28} {name:<30} {r['tracked']:>7} "
                f"{r['keyframes']:>3} {r['lost']:>5} ({r['recovered']:>3}) {r['ate_cm']:>7.2f} "
                f"{r['rpe_deg']:>8.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
