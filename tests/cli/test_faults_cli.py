"""Faults injected on purpose: full disks, SIGTERM, two runs in one folder, odd files."""

from __future__ import annotations

import errno
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nidtools.artifacts.frames import FramesWriter
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.cli import assert_one_line_error, run_nid
from tests.helpers.slam_frames import FAST

REPO = Path(__file__).resolve().parents[2]


def _sets(extra=()):
    return [a for item in (*FAST, *extra) for a in ("--set", item)]


def _no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _temp_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def _nid_process(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "nidtools.cli.main", *map(str, args)], cwd=REPO, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kwargs,
    )  # fmt: skip


# ------------------------------------------------------------------- full disk
def test_preprocess_on_a_full_disk_is_one_line_and_keeps_the_old_artifact(
    capsys, tiny_tum, tmp_path, monkeypatch
):
    out = tmp_path / "out"
    assert run_nid(capsys, "preprocess", tiny_tum, "-o", out, "--segmenter", "none", "-q")[0] == 0
    before = (out / "frames.h5").read_bytes()
    monkeypatch.setattr(FramesWriter, "_flush_one", _no_space)
    code, _, err = run_nid(capsys, "preprocess", tiny_tum, "-o", out, "--segmenter", "none")
    assert_one_line_error(code, err, "cannot write")
    assert err.strip().endswith("No space left on device")
    assert (out / "frames.h5").read_bytes() == before
    assert _temp_files(out) == []


@pytest.mark.slow
def test_slam_and_evaluate_on_a_full_disk_are_one_line(capsys, synth_frames, tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert run_nid(capsys, "slam", synth_frames, "-o", out, "--end", "2", "-q", *_sets())[0] == 0
    ckpt_before = (out / "ckpt.pt").read_bytes()
    with monkeypatch.context() as m:
        m.setattr(Path, "write_bytes", _no_space)  # how checkpoints are written
        code, _, err = run_nid(
            capsys, "slam", synth_frames, "-o", out, "--resume", out / "ckpt.pt", "--end", "3",
            "-q", *_sets(),
        )  # fmt: skip
    assert_one_line_error(code, err, f"cannot write {out / 'ckpt.pt'}: No space left on device")
    assert (out / "ckpt.pt").read_bytes() == ckpt_before
    assert _temp_files(out) == []
    with monkeypatch.context() as m:
        m.setattr(Path, "write_text", _no_space)
        code, _, err = run_nid(
            capsys, "evaluate", out / "traj.txt", "--gt", out / "traj.txt", "-o", out / "m.json"
        )
    assert_one_line_error(code, err, "No space left on device")
    assert not (out / "m.json").exists() and _temp_files(out) == []


# ---------------------------------------------------------------- SIGTERM, resume
@pytest.mark.slow
def test_sigterm_stops_slam_at_a_frame_checkpoints_and_resume_finishes(synth_frames, tmp_path):
    out = tmp_path / "run"
    proc = _nid_process("slam", synth_frames, "-o", out, "--threads", "1", "--end", "14", *_sets())
    log = out / "log.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline:
        if log.exists() and len(log.read_text().splitlines()) >= 3:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert "stopped by SIGTERM after frame" in err
    # The hint is the short form, with the run's --end kept; it is run as printed.
    hint = err.split("continue with `", 1)[1].split("`", 1)[0]
    assert hint == f"nid slam --resume {out / 'ckpt.pt'} --end 14"
    assert (out / "ckpt.pt").exists() and _temp_files(out) == []
    stopped = len(read_tum_trajectory(out / "traj.txt"))
    assert 3 <= stopped < 14
    res = subprocess.run(
        [sys.executable, "-m", "nidtools.cli.main", *shlex.split(hint)[1:], "-q"],
        cwd=REPO, capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert len(read_tum_trajectory(out / "traj.txt")) == 14
    # One record per frame: those redone after the resume replace the earlier ones.
    frames = [r["frame"] for r in map(json.loads, log.read_text().splitlines()) if "frame" in r]
    assert frames == list(range(14))


def test_sigterm_elsewhere_removes_the_temp_file_and_exits_143(tmp_path):
    """SIGTERM arrives inside a real atomic write, once its temporary file exists and
    holds the data: the file is removed, nothing takes the final name, exit 143."""
    code = (
        "import contextlib, os, signal, sys, time\n"
        "from nidtools.cli.main import main\n"
        "import nidtools.synth.sequence as seq\n"
        "real = seq.atomic_output\n"
        "@contextlib.contextmanager\n"
        "def interrupted(path):\n"
        "    with real(path) as tmp:\n"
        "        yield tmp\n"
        "        assert tmp.stat().st_size > 0, tmp\n"
        "        print('TEMP', tmp, path, flush=True)\n"
        "        os.kill(os.getpid(), signal.SIGTERM); time.sleep(5)\n"
        "seq.atomic_output = interrupted\n"
        f"main(['synth', '{tmp_path / 's'}', '--frames', '2', '--width', '64', '--height', '48',"
        " '-q'])\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 143, res.stderr
    assert "interrupted" in res.stderr and "Traceback" not in res.stderr
    _, tmp, final = res.stdout.split()  # the signal came while this temporary file existed
    assert not Path(tmp).exists() and not Path(final).exists()
    assert _temp_files(tmp_path / "s") == []


# ---------------------------------------------------------- two runs, one folder
def test_a_second_run_into_a_folder_in_use_is_refused(capsys, synth_frames, tmp_path):
    out = tmp_path / "run"
    hold = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time; from pathlib import Path\n"
         "from nidtools.artifacts.lock import output_lock\n"
         "with output_lock(Path(sys.argv[1]), 'nid slam'):\n"
         "    print('locked', flush=True); time.sleep(60)\n", str(out)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert hold.stdout.readline().strip() == "locked"
        code, _, err = run_nid(capsys, "slam", synth_frames, "-o", out, *_sets())
        assert_one_line_error(code, err, f"is in use by process {hold.pid}")
        assert sorted(p.name for p in out.iterdir()) == [".nid.lock"]  # nothing written
    finally:
        hold.kill()
        hold.wait()


# ------------------------------------------------------------ outputs and inputs
def test_extract_mesh_checks_its_output_before_any_work(capsys, tmp_path):
    code, _, err = run_nid(
        capsys, "extract-mesh", tmp_path / "missing.pt", "-o", "/proc/nid-x/mesh.ply"
    )
    assert_one_line_error(code, err, "/proc/nid-x")


def test_info_on_a_truncated_frames_file_is_one_line(capsys, tiny_tum, tmp_path):
    out = tmp_path / "out"
    assert run_nid(capsys, "preprocess", tiny_tum, "-o", out, "--segmenter", "none", "-q")[0] == 0
    data = (out / "frames.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    code, _, err = run_nid(capsys, "info", tmp_path / "cut.h5")
    assert_one_line_error(code, err, "truncated")


# ------------------------------------------------------------ evaluate extremes
def _tum(path: Path, xyz: np.ndarray) -> Path:
    lines = [f"{i * 0.1:.2f} {x:.17g} {y:.17g} {z:.17g} 0 0 0 1" for i, (x, y, z) in enumerate(xyz)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_evaluate_refuses_absurd_poses_and_drops_a_few_with_a_count(capsys, tmp_path):
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(40, 3))
    gt = _tum(tmp_path / "gt.txt", xyz)
    all_bad = xyz.copy()
    all_bad[:, 0] = 1e308
    code, _, err = run_nid(capsys, "evaluate", _tum(tmp_path / "a.txt", all_bad), "--gt", gt)
    assert_one_line_error(code, err, "absurd values")
    one_bad = xyz + rng.normal(scale=0.01, size=xyz.shape)
    one_bad[7, 0] = 1e300
    est = _tum(tmp_path / "b.txt", one_bad)
    code, _, err = run_nid(capsys, "evaluate", est, "--gt", gt, "-o", tmp_path / "m.json")
    assert code == 0, err
    assert "dropped 1 of 40 poses with values beyond 1e+06" in err
    assert "RuntimeWarning" not in err and "overflow" not in err
    ate = json.loads((tmp_path / "m.json").read_text())["trajectories"][0]["ate"]["trans_m"]
    assert np.isfinite(ate["rmse"]) and ate["rmse"] < 0.05


def test_a_rotation_the_fit_leaves_free_is_flagged(capsys, tmp_path):
    rng = np.random.default_rng(1)
    t = np.linspace(0, 0.1, 9)
    line = np.stack([t, 0.001 * rng.normal(size=9), 0.001 * rng.normal(size=9)], axis=1)
    gt = _tum(tmp_path / "gt.txt", line)
    est = _tum(tmp_path / "est.txt", line + rng.normal(scale=0.004, size=line.shape))
    code, out, err = run_nid(capsys, "evaluate", est, "--gt", gt, "-o", tmp_path / "m.json")
    assert code == 0, err
    assert "rotation ATE unreliable" in out and "--align origin or none" in out
    al = json.loads((tmp_path / "m.json").read_text())["trajectories"][0]["alignment"]
    assert al["degenerate"] is True and al["rotation_fit_deg"] > 5
    # A trajectory that spreads in 3-D pins the rotation: no flag.
    cloud = rng.normal(size=(50, 3))
    gt2 = _tum(tmp_path / "gt2.txt", cloud)
    est2 = _tum(tmp_path / "est2.txt", cloud + rng.normal(scale=0.004, size=cloud.shape))
    code, out, _ = run_nid(capsys, "evaluate", est2, "--gt", gt2, "-o", tmp_path / "m2.json")
    assert code == 0 and "unreliable" not in out
    al2 = json.loads((tmp_path / "m2.json").read_text())["trajectories"][0]["alignment"]
    assert al2["degenerate"] is False
