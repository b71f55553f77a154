"""Progress: a bar on a terminal, a plain line every N seconds in a log, nothing with --quiet."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

from nidtools.progress import Progress

REPO = Path(__file__).resolve().parents[1]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_a_terminal_it_writes_plain_lines_at_the_interval():
    out = io.StringIO()
    with Progress(4, "slam", "frame", stream=out, interval_s=0.0) as bar:
        bar.update()
        bar.set_postfix_str("building the map 3/30")
        bar.update(3)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("slam: 1/4 frames (25%), ") and "s/frame" in lines[0]
    assert lines[-1].startswith("slam: 4/4 frames (100%)")
    assert lines[-1].endswith("; building the map 3/30")
    assert "\r" not in out.getvalue()
    quiet = io.StringIO()
    with Progress(4, "slam", stream=quiet, interval_s=3600.0) as bar:
        bar.update(4)
    assert quiet.getvalue() == ""  # nothing before the interval is up


def test_on_a_terminal_it_draws_a_bar_and_disabled_it_is_silent():
    tty = _Tty()
    with Progress(3, "synth", stream=tty, interval_s=0.0) as bar:
        bar.update(3)
    assert "synth" in tty.getvalue() and "\r" in tty.getvalue()
    off = io.StringIO()
    with Progress(3, "synth", enabled=False, stream=off, interval_s=0.0) as bar:
        bar.update(3)
    assert off.getvalue() == ""


def test_a_batch_job_log_shows_where_a_run_is(tmp_path):
    env = {**os.environ, "NID_PROGRESS_SECONDS": "0"}
    res = subprocess.run(
        [sys.executable, "-m", "nidtools.cli.main", "synth", tmp_path / "s", "--frames", "3",
         "--width", "64", "--height", "48"],
        cwd=REPO, capture_output=True, text=True, env=env, check=True,
    )  # fmt: skip
    assert "synth: 3/3 frames (100%)" in res.stderr
