"""Benchmark ``nid preprocess`` end to end: frames per second, time per stage, peak memory.

Each size runs in a fresh process so its peak RSS is its own; memory that does not
grow with sequence length shows as the same peak for the short and the full run.

    python bench/bench_preprocess.py                       # fr1/rpy, 50 and 200 frames
    python bench/bench_preprocess.py --frames 200 --threads 2
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import FR1_RPY_200, SHARED_MODEL

DEFAULT_DATA = FR1_RPY_200
DEFAULT_MODEL = SHARED_MODEL


def child(dataset: Path, model: Path, frames: int, overrides: list[str]) -> None:
    from nidtools.config import resolve_config
    from nidtools.preprocess import run_preprocess

    cfg = resolve_config(
        ["tum"], {"preprocess.yolo.model": str(model), "dataset.end": frames}, overrides
    )
    with tempfile.TemporaryDirectory() as out:
        summary = run_preprocess(dataset, Path(out), cfg, progress=False)
        size_mb = summary.file_bytes / 1e6
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        json.dumps(
            {
                "frames": summary.frames,
                "seconds": summary.seconds,
                "fps": summary.fps,
                "ms_per_stage": {
                    k: 1000 * v / summary.frames for k, v in summary.stage_seconds.items()
                },
                "peak_rss_mb": peak_mb,
                "file_mb": size_mb,
            }
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--dataset", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ap.add_argument("--frames", type=int, nargs="+", default=[50, 200])
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.dataset, args.model, args.frames[0], args.overrides)
        return
    for path in (args.dataset, args.model):
        if not path.exists():
            sys.exit(
                f"missing {path}: this benchmark needs ../shared (see ../shared/data/README.md)"
            )
    print(f"dataset {args.dataset.name}, model {args.model.name}")
    print(f"{'frames':>6} {'s':>6} {'fps':>6} {'peak MB':>8} {'file MB':>8}  ms per frame by stage")
    for n in args.frames:
        cmd = [
            sys.executable,
            __file__,
            "--child",
            "--dataset",
            str(args.dataset),
            "--model",
            str(args.model),
            "--frames",
            str(n),
        ]
        for o in args.overrides:
            cmd += ["--set", o]
        res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        stages = ", ".join(f"{k} {v:.1f}" for k, v in res["ms_per_stage"].items())
        print(
            f"{res['frames']:>6} {res['seconds']:>6.1f} {res['fps']:>6.1f} "
            f"{res['peak_rss_mb']:>8.0f} {res['file_mb']:>8.1f}  {stages}"
        )


if __name__ == "__main__":
    main()
