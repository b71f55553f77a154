"""The mapping process killed, stopped or out of memory: the run ends within seconds with
one line, keeps a checkpoint of what it tracked, and ``--resume`` finishes it."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nidtools.trajectory import read_tum_trajectory
from tests.helpers.slam_frames import FAST, make_frames

REPO = Path(__file__).resolve().parents[2]
FRAMES = 40
LIMIT_S = 30.0
"""The issue's bar: every case ends this soon after the fault."""

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> Path:
    return make_frames(tmp_path_factory.mktemp("faults"), frames=FRAMES)


def _sets() -> list[str]:
    return [a for item in FAST for a in ("--set", item)]


def _start(frames: Path, out: Path, session: bool = False) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "nidtools.cli.main", "slam", str(frames), "-o", str(out),
         "--threads", "2", "-q", *_sets()],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=session,
    )  # fmt: skip


def _cmdline(pid: str) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _children(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/task/{pid}/children").read_text().split()


def _mapping_child(proc: subprocess.Popen, out: Path) -> int:
    """The mapping process's pid, once a few frames are logged (the run is under way)."""
    deadline = time.time() + 120
    log = out / "log.jsonl"
    while time.time() < deadline:
        # The mapping process is forked by multiprocessing's forkserver, a child of the
        # run (beside the resource tracker); where there is none, the run's other child.
        kids = _children(proc.pid)
        servers = [k for k in kids if b"forkserver" in _cmdline(k)]
        if servers:
            kids = _children(int(servers[0]))
        mapping = [k for k in kids if b"resource_tracker" not in _cmdline(k)]
        if mapping and log.exists() and len(log.read_text().splitlines()) >= 4:
            return int(mapping[0])
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.05)
    pytest.fail("the run never got going")


def _ends_with_one_line(proc: subprocess.Popen, code: int, match: str) -> str:
    t0 = time.time()
    try:
        _, err = proc.communicate(timeout=LIMIT_S + 30)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("the run hung after the mapping process failed")
    assert time.time() - t0 < LIMIT_S, f"took {time.time() - t0:.0f} s"
    assert proc.returncode == code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert match in lines[0], err
    return lines[0]


def _resumes(frames: Path, out: Path) -> None:
    tracked = len(read_tum_trajectory(out / "traj.txt"))
    # On a loaded machine tracking can finish every frame before the mapping process
    # fails (in the final mapping pass): the checkpoint then holds them all.
    assert 4 <= tracked <= FRAMES
    # A few frames past the failure show that the checkpoint continues (or, with every
    # frame tracked, the resume runs the final mapping pass); one thread maps here, with
    # no mapping process to start (threads may differ on resume).
    end = min(tracked + 3, FRAMES)
    until = ["--end", str(end)] if end > tracked else []
    res = subprocess.run(
        [sys.executable, "-m", "nidtools.cli.main", "slam", str(frames), "-o", str(out),
         "--resume", str(out / "ckpt.pt"), *until, "--threads", "1", "-q", *_sets()],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert len(read_tum_trajectory(out / "traj.txt")) == end
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_a_killed_mapping_process_ends_the_run_and_keeps_a_resumable_checkpoint(frames, tmp_path):
    out = tmp_path / "run"
    proc = _start(frames, out)
    child = _mapping_child(proc, out)
    subprocess.run(["kill", "-KILL", str(child)], check=True)
    line = _ends_with_one_line(proc, 1, "error: the mapping process was killed (SIGKILL) at ")
    assert "out-of-memory" in line and "--resume" in line
    _resumes(frames, out)


def test_sigterm_while_the_mapping_process_is_stopped_ends_with_143(frames, tmp_path):
    out = tmp_path / "run"
    proc = _start(frames, out)
    child = _mapping_child(proc, out)
    subprocess.run(["kill", "-STOP", str(child)], check=True)
    proc.send_signal(signal.SIGTERM)
    try:
        line = _ends_with_one_line(proc, 143, "interrupted: stopped by SIGTERM: ")
    finally:
        subprocess.run(["kill", "-KILL", str(child)], check=False)
    assert "stopped" in line and "--resume" in line
    _resumes(frames, out)


def test_a_stopped_mapping_process_alone_ends_the_run(frames, tmp_path):
    out = tmp_path / "run"
    proc = _start(frames, out)
    child = _mapping_child(proc, out)
    subprocess.run(["kill", "-STOP", str(child)], check=True)
    try:
        _ends_with_one_line(proc, 1, "is stopped (SIGSTOP or SIGTSTP)")
    finally:
        subprocess.run(["kill", "-KILL", str(child)], check=False)
    _resumes(frames, out)


def test_a_stopped_forkserver_ends_the_run_instead_of_hanging_it(frames, tmp_path):
    # The mapping process's forkserver stopped mid-run: it could neither report the
    # mapping process's end nor fork another, and nid slam hung at exit (117 s, only
    # SIGKILL ended it). Now the run fails within the bar, its checkpoint resumable.
    out = tmp_path / "run"
    proc = _start(frames, out)
    _mapping_child(proc, out)
    server = next(int(k) for k in _children(proc.pid) if b"forkserver" in _cmdline(k))
    subprocess.run(["kill", "-STOP", str(server)], check=True)
    try:
        line = _ends_with_one_line(proc, 1, f"forkserver (pid {server}) is stopped")
    finally:
        subprocess.run(["kill", "-KILL", str(server)], check=False)
    assert "--resume" in line
    _resumes(frames, out)


def _tracker(proc: subprocess.Popen) -> int:
    return next(int(k) for k in _children(proc.pid) if b"resource_tracker" in _cmdline(k))


def test_a_killed_resource_tracker_costs_one_warning_not_tracebacks(frames, tmp_path):
    # Relaunched empty, the tracker printed a KeyError traceback for each semaphore the
    # run unlinked (six); the run's own results were whole.
    out = tmp_path / "run"
    proc = _start(frames, out)
    _mapping_child(proc, out)
    subprocess.run(["kill", "-KILL", str(_tracker(proc))], check=True)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "KeyError" not in err, err
    assert len(read_tum_trajectory(out / "traj.txt")) == FRAMES


def test_a_stopped_resource_tracker_is_not_left_behind(frames, tmp_path):
    out = tmp_path / "run"
    proc = _start(frames, out)
    _mapping_child(proc, out)
    tracker = _tracker(proc)
    subprocess.run(["kill", "-STOP", str(tracker)], check=True)
    try:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        assert f"the resource tracker (pid {tracker}) was stopped; it was continued" in err
        deadline = time.time() + 10
        while Path(f"/proc/{tracker}").exists() and time.time() < deadline:
            time.sleep(0.1)
        assert not Path(f"/proc/{tracker}").exists(), "the tracker was left behind"
    finally:
        subprocess.run(["kill", "-KILL", str(tracker)], check=False, capture_output=True)


def test_a_mapping_process_out_of_memory_ends_the_run(frames, tmp_path):
    out = tmp_path / "run"
    proc = _start(frames, out)
    child = _mapping_child(proc, out)
    # Its address space capped where it stands: the next big allocation fails.
    vm = Path(f"/proc/{child}/status").read_text().split("VmSize:")[1].split()[0]
    cap = int(vm) * 1024
    resource.prlimit(child, resource.RLIMIT_AS, (cap, cap))
    line = _ends_with_one_line(proc, 1, "error: ")
    assert "memory" in line or "could not send its reply" in line, line
    _resumes(frames, out)


def test_a_mapping_process_failing_at_the_last_checkpoint_still_keeps_one(
    synth_frames, fast_config, tmp_path, monkeypatch
):
    # Tracking can finish every frame before the mapping process fails: then the last
    # checkpoint's request for the map is what fails (out of memory for the state it
    # sends, as the test above does on a loaded machine). What was tracked is kept.
    import dataclasses

    from nidtools.slam import run_slam
    from nidtools.slam.mapping.map_server import MappingError, Reply
    from nidtools.slam.mapping.remote_map import RemoteMap
    from nidtools.slam.run.checkpoint import load_checkpoint

    def state_fails(self):
        return Reply.failed(MappingError("the mapping process could not send its reply"))

    monkeypatch.setattr(RemoteMap, "state", state_fails)
    config = dataclasses.replace(fast_config, slam=dataclasses.replace(fast_config.slam, threads=2))
    out = tmp_path / "run"
    with pytest.raises(MappingError, match=r"could not send its reply; the 16 frames .*--resume"):
        run_slam(synth_frames, out, config, progress=False)
    assert len(load_checkpoint(out / "ckpt.pt")["state"]["poses"]) == 16
    assert len(read_tum_trajectory(out / "traj.txt")) == 16
    monkeypatch.undo()
    run_slam(synth_frames, out, fast_config, resume=out / "ckpt.pt", progress=False)
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_a_killed_run_leaves_no_process_behind(frames, tmp_path):
    out = tmp_path / "run"
    proc = _start(frames, out)
    child = _mapping_child(proc, out)
    helpers = [int(k) for k in _children(proc.pid)]  # the forkserver, the resource tracker
    proc.kill()
    proc.wait()
    deadline = time.time() + 10
    left = [child, *helpers]
    while left and time.time() < deadline:
        left = [pid for pid in left if _alive(pid)]
        time.sleep(0.1)
    assert not left, [_cmdline(str(pid)) for pid in left]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie is gone but for its parent's wait


def test_sigterm_to_the_whole_process_group_checkpoints_and_ends_with_143(frames, tmp_path):
    # As a scheduler stops a job: every process of the group gets the signal. The mapping
    # process and its forkserver ignore it, so the run can still fetch the map to checkpoint.
    out = tmp_path / "run"
    proc = _start(frames, out, session=True)
    _mapping_child(proc, out)
    os.killpg(proc.pid, signal.SIGTERM)
    line = _ends_with_one_line(proc, 143, "interrupted: stopped by SIGTERM after frame ")
    assert "the checkpoint is written" in line
    _resumes(frames, out)


def _start_with_fault(frames: Path, out: Path, fault: str, *sets: str) -> subprocess.Popen:
    """A run whose mapping process meets ``fault`` (``NID_TEST_MAP_FAULT``, the map
    server's test hook): ``memory:N`` raises a real MemoryError in its N-th round,
    ``drop:N`` sends no reply to its N-th request."""
    extra = [a for s in sets for a in ("--set", s)]
    return subprocess.Popen(
        [sys.executable, "-m", "nidtools.cli.main", "slam", str(frames), "-o", str(out),
         "--threads", "2", "-q", *_sets(), *extra],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "NID_TEST_MAP_FAULT": fault},
    )  # fmt: skip


def test_a_memory_error_in_the_mapping_process_keeps_the_map_of_the_checkpoint_before(
    frames, tmp_path
):
    """A real MemoryError in the mapping process (its 25th round, after the periodic
    checkpoints of frames 10 and 20 stored maps): the run ends with the memory line, not
    a generic one, and the checkpoint it leaves holds the map of frame 20's checkpoint,
    not "no map yet"; ``--resume`` finishes the run. Broken by reporting it as any
    mapping failure (the line), or by storing the empty map (the checkpoint)."""
    from nidtools.slam.run.checkpoint import load_checkpoint

    out = tmp_path / "run"
    proc = _start_with_fault(frames, out, "memory:25", "slam.checkpoint_every=10")
    line = _ends_with_one_line(proc, 1, "the mapping process ran out of memory (MemoryError")
    assert "the map as of the checkpoint before, ckpt.pt" in line, line
    state = load_checkpoint(out / "ckpt.pt")["state"]
    assert state["map"] is not None and state["map_rounds"] >= 20
    assert 20 <= len(state["poses"]) <= FRAMES
    _resumes(frames, out)


def test_a_reply_the_mapping_process_never_sent_ends_the_run_with_one_line(frames, tmp_path):
    """The mapping process answers its 12th request not at all and goes on: the next
    reply carries the next request's number, and the run ends saying which reply was
    lost instead of taking it for the one it waited for (or waiting forever). Broken by
    dropping the sequence check: the run goes on with a wrong reply."""
    out = tmp_path / "run"
    proc = _start_with_fault(frames, out, "drop:12")
    line = _ends_with_one_line(proc, 1, "reply to request 12 was lost (got one to 13)")
    assert line.startswith("error: ")
