"""Benchmark ``nid preprocess`` end to end: frames per second, time per stage, peak memory.

Each size runs in a fresh process so its peak RSS is its own; memory that does not
grow with sequence length shows as the same peak for the short and the full run.

    python bench/bench_preprocess.py                       # fr1/rpy, 50 and 200 frames
    python bench/bench_preprocess.py --frames 200 --threads 2
    python bench/bench_preprocess.py --baseline a5e8d4e    # and the old code, in this run

With ``--baseline REV`` each size runs on the old code and then on this checkout, one
after the other, and a ratio row follows (time new / old; below 1 is faster).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import FR1_RPY_200, SHARED_MODEL, add_baseline_option, checkout, child_json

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
    add_baseline_option(ap)
    args = ap.parse_args()
    if args.child:
        child(args.dataset, args.model, args.frames[0], args.overrides)
        return
    for path in (args.dataset, args.model):
        if not path.exists():
            sys.exit(
                f"missing {path}: this benchmark needs ../shared (see ../shared/data/README.md)"
            )
    old = checkout(args.baseline) if args.baseline else None
    print(f"dataset {args.dataset.name}, model {args.model.name}")
    print(f"{'frames':>6} {'s':>6} {'fps':>6} {'peak MB':>8} {'file MB':>8}  ms per frame by stage")
    for n in args.frames:
        cmd = [__file__, "--child", "--dataset", args.dataset, "--model", args.model]
        cmd += ["--frames", str(n), *(x for o in args.overrides for x in ("--set", o))]
        if old is not None:
            before = child_json(cmd, old)
            _row(before, f"  (old: {args.baseline})")
        res = child_json(cmd)
        _row(res, "  (this checkout)" if old is not None else "")
        if old is not None:
            print(
                f"{'':>6} time new / old {res['seconds'] / before['seconds']:.2f}x, peak memory "
                f"{res['peak_rss_mb'] / before['peak_rss_mb']:.2f}x (measured one after the other)"
            )


def _row(res: dict, label: str) -> None:
    stages = ", ".join(f"{k} {v:.1f}" for k, v in res["ms_per_stage"].items())
    print(
        f"{res['frames']:>6} {res['seconds']:>6.1f} {res['fps']:>6.1f} "
        f"{res['peak_rss_mb']:>8.0f} {res['file_mb']:>8.1f}  {stages}{label}"
    )


if __name__ == "__main__":
    main()
