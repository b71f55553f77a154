"""bench/bench_spread.py: each start's run is tracking from that frame on, scored against
the frames file's own ground truth as ``nid evaluate`` scores it."""

from __future__ import annotations

import json
import subprocess
import sys

from bench._common import REPO
from bench.bench_spread import child


def _child(capsys, frames, start, sets=()):
    child(frames, start, list(sets))
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_a_later_start_tracks_fewer_frames_and_is_scored_on_them(synth_frames, capsys):
    first = _child(capsys, synth_frames, 0)
    later = _child(capsys, synth_frames, 3)
    assert first["lost"] == 0 and later["lost"] == 0
    assert 0 < first["ate_cm"] < 2.0 and 0 < later["ate_cm"] < 2.0  # a static synthetic room
    assert first["md5"] != later["md5"]
    assert _child(capsys, synth_frames, 0) == first  # one start, one outcome


def test_overrides_reach_the_run(synth_frames, capsys):
    base = _child(capsys, synth_frames, 0)
    other = _child(capsys, synth_frames, 0, ["slam.tracking.iterations=[2,1,1]"])
    assert other["md5"] != base["md5"]


def test_without_frames_files_it_says_what_to_give():
    res = subprocess.run(
        [sys.executable, str(REPO / "bench" / "bench_spread.py")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and "frames.h5" in res.stderr


def test_a_setting_is_compared_with_the_defaults_start_by_start(synth_frames):
    res = subprocess.run(
        [sys.executable, str(REPO / "bench" / "bench_spread.py"), str(synth_frames),
         "--starts", "2", "--set", "slam.tracking.iterations=[2,1,1]", "--against-defaults"],
        capture_output=True, text=True, cwd=REPO,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "defaults: mean" in res.stdout and "of 2 starts" in res.stdout
    assert len([line for line in res.stdout.splitlines() if line[:5].strip().isdigit()]) == 2


def test_against_the_defaults_needs_a_setting(synth_frames):
    res = subprocess.run(
        [sys.executable, str(REPO / "bench" / "bench_spread.py"), str(synth_frames),
         "--against-defaults"],
        capture_output=True, text=True, cwd=REPO,
    )  # fmt: skip
    assert res.returncode == 2 and "give --set" in res.stderr
