"""``nid slam`` beside other jobs: how much slower than alone.

    python bench/bench_contention.py                 # 20 frames, 320x240
    python bench/bench_contention.py --frames 40 --repeats 3 --json out.json

What ``make -j`` and Snakemake meet on their first run. On one synthetic sequence
(``nid synth``, static room, preprocessed once), each case runs ``nid slam`` as a user
runs it, in fresh processes, and times the whole command (start-up included):

* ``busy``: default threads, with one busy process beside it (``python -c 'while 1:
  pass'``), against the same alone: bar <= 2.5x;
* ``busy, --threads 1``: the same with one thread;
* ``pair, --threads 1``: two ``nid slam --threads 1`` jobs started together; the later
  to finish against one alone: bar <= 1.3x;
* ``extract-mesh busy`` and ``preprocess busy`` (60 frames of fr1/rpy with the shared
  YOLO model when ``../shared`` has them): the other stages beside a busy process.

Each ratio's two sides are measured back to back (alternating, ``--repeats`` times,
medians), so slow drifts of a shared machine cancel. Check ``uptime`` first: other
load on the machine is a competing job this bench does not know about.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import FR1_RPY_200, REPO, Bars, add_check_option, nid
from bench._common import SHARED_MODEL as MODEL

BARS = {"busy": 2.5, "pair, --threads 1": 1.3}


def _slam_cmd(frames_h5: Path, out: Path, threads: int | None) -> list[str]:
    cmd = [
        sys.executable,
        "-m",
        "nidtools.cli.main",
        "slam",
        str(frames_h5),
        "-o",
        str(out),
        "--quiet",
    ]
    # --set rather than --threads: the same bench runs on older checkouts for a baseline.
    return cmd if threads is None else [*cmd, "--set", f"slam.threads={threads}"]


def _run_timed(cmds: list[list[str]]) -> float:
    """Start every command at once; seconds until the last one ends."""
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, cwd=REPO, stderr=subprocess.PIPE, text=True) for c in cmds]
    for p, c in zip(procs, cmds, strict=True):
        _, err = p.communicate()
        if p.returncode != 0:
            sys.exit(f"{' '.join(c)} failed:\n{err}")
    return time.perf_counter() - t0


class _Busy:
    """One process that spins on a CPU for as long as the block runs."""

    def __enter__(self):
        self.proc = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
        time.sleep(0.5)  # let it take its CPU
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()


def _nid_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "nidtools.cli.main", *map(str, args)]


def _timed_case(make_cmd, work: Path, name: str, threads, busy: bool, jobs: int) -> float:
    """Seconds for ``jobs`` copies of ``make_cmd(out, threads)`` started together."""
    cmds = [make_cmd(work / f"{name}-{i}", threads) for i in range(jobs)]
    if busy:
        with _Busy():
            return _run_timed(cmds)
    return _run_timed(cmds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--repeats", type=int, default=1, help="measurements per side [1]")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    add_check_option(ap)
    args = ap.parse_args()
    bars = Bars()

    print(
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}, "
        f"{len(os.sched_getaffinity(0))} CPUs; {args.frames} frames {args.width}x{args.height}"
    )
    with tempfile.TemporaryDirectory(prefix="nid-contention-") as tmp:
        work = Path(tmp)
        seq = work / "seq"
        nid(
            "synth",
            seq,
            "--frames",
            args.frames,
            "--width",
            args.width,
            "--height",
            args.height,
            "--actors",
            0,
            "--quiet",
        )
        nid("preprocess", seq, "-o", work / "pre", "--segmenter", "none", "--quiet")
        frames_h5 = work / "pre" / "frames.h5"

        def slam(out: Path, threads) -> list[str]:
            return _slam_cmd(frames_h5, out, threads)

        _timed_case(slam, work, "warm", 1, False, 1)  # page cache, .pyc files; its ckpt below

        def mesh(out: Path, threads) -> list[str]:
            return _nid_cmd("extract-mesh", work / "warm-0" / "ckpt.pt", "-o", f"{out}.ply", "-q")

        preprocess_input = ["--segmenter", "none"]
        real = FR1_RPY_200
        if MODEL.exists() and real.is_dir():  # the network is what runs thread pools here
            preprocess_input = ["--model", MODEL, "--end", 60]

        def preprocess(out: Path, threads) -> list[str]:
            src = real if "--model" in preprocess_input else seq
            return _nid_cmd("preprocess", src, "-o", out, *preprocess_input, "-q")

        # name: (command, (threads, beside a busy process?, jobs) of each side of the ratio)
        ratios = {
            "busy": (slam, (None, False, 1), (None, True, 1)),
            "busy, --threads 1": (slam, (1, False, 1), (1, True, 1)),
            "pair, --threads 1": (slam, (1, False, 1), (1, False, 2)),
            "extract-mesh busy": (mesh, (None, False, 1), (None, True, 1)),
            "preprocess busy": (preprocess, (None, False, 1), (None, True, 1)),
        }
        if "--model" in preprocess_input:
            print("preprocess: 60 frames of fr1/rpy with the shared YOLO model")
        rows = {}
        for name, (make_cmd, base, test) in ratios.items():
            t_base, t_test = [], []
            for r in range(args.repeats):
                t_base.append(_timed_case(make_cmd, work, f"b{r}-{len(rows)}", *base))
                t_test.append(_timed_case(make_cmd, work, f"t{r}-{len(rows)}", *test))
            alone, beside = statistics.median(t_base), statistics.median(t_test)
            rows[name] = {"alone_s": alone, "contended_s": beside, "ratio": beside / alone}
            print(
                f"{name:20s} alone {alone:6.1f} s   contended {beside:6.1f} s   "
                f"{beside / alone:5.2f}x",
                flush=True,
            )
            if name in BARS:  # both sides timed here, one after the other
                bars.check(f"{name} time ratio", beside / alone, BARS[name])
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    bars.finish(args.check)


if __name__ == "__main__":
    main()
