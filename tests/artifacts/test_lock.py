"""One writer per output folder; leftovers of dead writers removed."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time

import pytest

from nidtools.artifacts.lock import LOCK_FILENAME, output_lock, remove_stale_temp_files
from nidtools.errors import ArtifactError

HOLD = (
    "import sys, time\n"
    "from pathlib import Path\n"
    "from nidtools.artifacts.lock import output_lock\n"
    "with output_lock(Path(sys.argv[1]), 'nid slam'):\n"
    "    print('locked', flush=True)\n"
    "    time.sleep(60)\n"
)


def _holder(folder):
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_writer_is_refused_with_the_holders_pid(tmp_path):
    proc = _holder(tmp_path / "run")
    try:
        with pytest.raises(
            ArtifactError, match=f"run/ is in use by process {proc.pid} \\(nid slam\\)"
        ):
            with output_lock(tmp_path / "run", "nid preprocess"):
                pass
    finally:
        proc.kill()
        proc.wait()


def test_a_killed_holders_lock_is_taken_over_with_a_warning(tmp_path, caplog):
    proc = _holder(tmp_path / "run")
    proc.kill()  # SIGKILL: the kernel drops the flock, the file keeps the PID
    proc.wait()
    assert (tmp_path / "run" / LOCK_FILENAME).exists()
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        with output_lock(tmp_path / "run", "nid slam"):
            pass
    assert f"locked by process {proc.pid}" in caplog.text and "taking it over" in caplog.text
    assert not (tmp_path / "run" / LOCK_FILENAME).exists()  # released: no clutter


def test_the_lock_is_reentrant_in_one_process_and_a_failed_run_leaves_no_new_folder(tmp_path):
    with output_lock(tmp_path / "a", "nid demo"):
        with output_lock(tmp_path / "a", "nid slam"):  # demo runs every stage there
            pass
        assert (tmp_path / "a" / LOCK_FILENAME).exists()
    with pytest.raises(RuntimeError):
        with output_lock(tmp_path / "new", "nid preprocess"):
            raise RuntimeError("failed")
    assert not (tmp_path / "new").exists()
    (tmp_path / "old").mkdir()
    with pytest.raises(RuntimeError):
        with output_lock(tmp_path / "old", "nid preprocess"):
            raise RuntimeError("failed")
    assert (tmp_path / "old").is_dir()  # an existing folder is never removed


def test_temp_files_of_dead_writers_are_removed_and_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".ckpt.pt.{dead_pid}.abc123.tmp"
    live = tmp_path / f".frames.h5.{os.getpid()}.xyz789.tmp"
    old_style = tmp_path / ".traj.txt.k2j4h5.tmp"
    young_old_style = tmp_path / ".log.jsonl.q1w2e3.tmp"
    keep = tmp_path / "ckpt.pt"
    for p in (stale, live, old_style, young_old_style, keep):
        p.write_bytes(b"x" * 10)
    hour_ago = time.time() - 7200
    os.utime(old_style, (hour_ago, hour_ago))
    assert remove_stale_temp_files(tmp_path) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [live.name, young_old_style.name, keep.name]
    )
