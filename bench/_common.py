"""Helpers shared by the benchmarks: run `nid` as a user would, in a fresh process; run
the same measurement on an older revision in the same run (``--baseline REV``); check
the bars a bench states."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CODE_ENV = "NID_BENCH_CODE"
"""A checkout whose ``nidtools`` this process (a bench's child) measures; set by
:func:`child_json` for ``--baseline``. The bench's own helpers stay this repository's."""
if os.environ.get(CODE_ENV):
    sys.path.insert(0, os.environ[CODE_ENV])
CODE = Path(os.environ.get(CODE_ENV) or REPO)
SHARED = REPO.parent / "shared"
"""The workplace's real data and model (../shared); every bench takes its paths from here."""
SHARED_MODEL = SHARED / "models" / "yolov8n-seg_int8.onnx"
TUM = SHARED / "data" / "tum"
BONN = SHARED / "data" / "bonn"
"""Bonn RGB-D Dynamic segments (TUM layout), e.g. ``rgbd_bonn_crowd_frames206-430``."""
FR1_RPY_200 = TUM / "rgbd_dataset_freiburg1_rpy_first200"


_RUN_CLI = (
    "import sys; "
    # An editable install's finder would map nidtools.cli to this checkout's cli/ even
    # when another checkout's nidtools is measured (the working directory's): drop it.
    "sys.meta_path[:] = [f for f in sys.meta_path"
    " if 'editable' not in str(getattr(f, '__module__', ''))]; "
    # Called, not run as __main__: a mapping process's forkserver would import __main__
    # again by name, in a fresh interpreter where the editable finder is back.
    "from nidtools.cli.main import console; sys.argv[0] = 'nid'; console()"
)


def nid(*args, code: Path | None = None) -> str:
    """Run ``nid ARGS`` in a fresh Python process, of the checkout ``code`` (default: the
    one this process measures); exit with its stderr if it fails."""
    res = subprocess.run(
        [sys.executable, "-c", _RUN_CLI, *map(str, args)],
        cwd=code or CODE,
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        sys.exit(f"nid {' '.join(map(str, args))} failed:\n{res.stderr}")
    return res.stdout


def add_check_option(parser: argparse.ArgumentParser) -> None:
    """``--check`` (the default) / ``--no-check``: whether a missed bar fails the bench."""
    parser.add_argument(
        "--check",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="exit 1 when a bar printed below is missed (default); --no-check only prints",
    )


@dataclass
class Bars:
    """The bars a benchmark states, each checked where its figure is measured.

    :meth:`check` prints one verdict line per bar; :meth:`finish` prints the tally and,
    with ``enforce`` (``--check``), exits 1 if any was missed, so that a script or CI
    running the bench sees a regression, not only a reader of its output."""

    results: list[tuple[str, bool]] = field(default_factory=list)

    def check(self, name: str, value: float, bound: float, at_most: bool = True) -> bool:
        """Bar ``value <= bound`` (``at_most``) or ``value >= bound``; prints the verdict."""
        ok = value <= bound if at_most else value >= bound
        op = "<=" if at_most else ">="
        print(f"bar {name}: {value:.3g} {op} {bound:g}  {'ok' if ok else 'MISSED'}", flush=True)
        self.results.append((name, ok))
        return ok

    def finish(self, enforce: bool) -> None:
        missed = [name for name, ok in self.results if not ok]
        print(f"bars: {len(self.results) - len(missed)} of {len(self.results)} met", flush=True)
        if missed and enforce:
            sys.exit(f"missed: {', '.join(missed)} (--no-check to only print)")


def add_baseline_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--baseline",
        metavar="REV",
        help="also measure the code of git revision REV (a worktree of it), one after the "
        "other with this checkout's in the same run, and print the ratios new / old",
    )


def checkout(rev: str) -> Path:
    """A git worktree of ``rev`` (made once, in the temporary folder)."""
    sha = subprocess.run(
        ["git", "rev-parse", "--verify", f"{rev}^{{commit}}"],
        cwd=REPO, capture_output=True, text=True,
    )  # fmt: skip
    if sha.returncode != 0:
        sys.exit(f"--baseline {rev}: not a revision of {REPO}")
    path = Path(tempfile.gettempdir()) / f"nid-bench-{sha.stdout.strip()[:12]}"
    if not (path / "nidtools").is_dir():
        subprocess.run(
            ["git", "worktree", "add", "--detach", "--force", str(path), sha.stdout.strip()],
            cwd=REPO, check=True, capture_output=True,
        )  # fmt: skip
    return path


def child_json(argv: list[str], code: Path | None = None) -> dict:
    """Run ``python ARGV`` (a bench's child mode) measuring the checkout ``code`` (None:
    this one) and return the JSON of its last output line."""
    env = dict(os.environ)
    if code is not None:
        env[CODE_ENV] = str(code)
    res = subprocess.run(
        [sys.executable, *map(str, argv)], capture_output=True, text=True, env=env, cwd=REPO
    )
    if res.returncode != 0:
        sys.exit(f"{' '.join(map(str, argv))} failed:\n{res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])
