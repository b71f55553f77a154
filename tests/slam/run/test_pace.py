"""``slam.pace: realtime``: frames as a live sensor delivers them; what tracking and
mapping cannot keep up with is dropped and said so."""

from __future__ import annotations

import json

import numpy as np
import pytest

import nidtools.slam.run.pipeline as pipeline
from nidtools.config import resolve_config
from nidtools.slam import run_slam
from nidtools.slam.run.pace import FrameChoice, SensorClock
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.slam_frames import FAST


class _FakeTime:
    def __init__(self):
        self.t = 0.0
        self.slept: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def test_the_sensor_clock_delivers_frames_at_their_timestamps():
    fake = _FakeTime()
    clock = SensorClock(np.arange(10) / 10.0 + 5.0, start=2, now=fake.now, sleep=fake.sleep)
    assert clock.latest() == 2  # the start frame is there at once
    fake.t = 0.25  # frames 3 and 4 delivered (0.1 and 0.2 s after frame 2)
    assert clock.latest() == 4
    assert clock.next_frame(2, 10) == 4  # the newest: frame 3 is dropped
    assert clock.next_frame(4, 10) == 5 and fake.slept[-1] == pytest.approx(0.05)  # waits
    fake.t = 100.0
    assert clock.next_frame(5, 10) == 9 and clock.next_frame(9, 10) == 10  # then the end


def _with_clock_speed(monkeypatch, speed: float) -> None:
    """Run realtime with the recording's clock ``speed`` times as fast as it was."""

    class Scaled(SensorClock):
        def __init__(self, timestamps_s, start=0):
            super().__init__(np.asarray(timestamps_s) / speed, start)

    monkeypatch.setattr(pipeline, "SensorClock", Scaled)


@pytest.mark.slow
def test_realtime_drops_what_tracking_cannot_keep_up_with_and_logs_it(
    synth_frames, tmp_path, monkeypatch
):
    _with_clock_speed(monkeypatch, 50.0)  # a 1500 Hz camera: most frames come too fast
    cfg = resolve_config(overrides=[*FAST, "slam.pace=realtime", "slam.threads=2"])
    summary = run_slam(synth_frames, tmp_path / "rt", cfg, progress=False)
    assert summary.pace == "realtime" and summary.dropped > 0
    assert summary.tracked + summary.dropped == summary.frames == 16
    est = read_tum_trajectory(tmp_path / "rt" / "traj.txt")
    assert len(est) == summary.tracked
    *records, closing = [
        json.loads(line) for line in (tmp_path / "rt" / "log.jsonl").read_text().splitlines()
    ]
    assert [r["frame"] for r in records] == list(range(16))  # one record per frame, in order
    dropped = [r["frame"] for r in records if (r["skipped"] or "").startswith("dropped")]
    assert len(dropped) == summary.dropped
    assert {round(t * 1e6) for t in est.timestamps_s}.isdisjoint(
        round(r["timestamp"] * 1e6) for r in records if r["frame"] in dropped
    )
    run = closing["run"]
    assert run["pace"] == "realtime" and run["dropped"] == summary.dropped
    assert (
        run["rounds_dropped"]
        == summary.rounds_dropped
        == sum(bool(r.get("map_dropped")) for r in records)
    )


def test_a_frame_choice_gives_the_next_chosen_frame_and_delivers_every_frame():
    choice = FrameChoice([9, 3, 0, 4, 3])(np.arange(16) / 30, 0)
    assert [choice.next_frame(done, 16) for done in (0, 3, 4, 8, 9)] == [3, 4, 9, 9, 16]
    assert choice.next_frame(3, 4) == 4  # at most the end
    assert choice.latest() == 15


def test_a_fixed_frame_choice_drops_the_others_the_same_every_run(synth_frames, tmp_path):
    """The frames to track fixed in advance (a realtime run's, replayed): the others are
    logged dropped, and two runs give the same trajectory bit for bit."""
    cfg = resolve_config(overrides=[*FAST, "slam.pace=realtime", "slam.threads=2"])
    taken = [0, 1, 4, 5, 9, 12, 13, 15]
    for name in ("a", "b"):
        summary = run_slam(
            synth_frames, tmp_path / name, cfg, progress=False, frame_choice=FrameChoice(taken)
        )
        assert summary.dropped == 16 - len(taken)
    *records, _ = [
        json.loads(line) for line in (tmp_path / "a" / "log.jsonl").read_text().splitlines()
    ]
    assert [r["frame"] for r in records if not r["skipped"]] == taken
    assert (tmp_path / "a" / "traj.txt").read_text() == (tmp_path / "b" / "traj.txt").read_text()


@pytest.mark.slow
def test_realtime_that_keeps_up_tracks_every_frame_as_offline_does(
    synth_frames, tmp_path, monkeypatch
):
    """A camera that delivers each frame only once tracking has waited for it (its clock
    advances in the run's waits alone, so no machine is too slow for it): no frame is
    dropped, the run waited the recording's 15 frame periods for them, and the
    trajectory is the offline run's (tracking never reads the map, whose rounds may
    drop). Broken by ``SensorClock.next_frame`` skipping a frame it need not (``done +
    2``): frames dropped."""
    fake = _FakeTime()

    class Patient(SensorClock):
        def __init__(self, timestamps_s, start=0):
            super().__init__(timestamps_s, start, now=fake.now, sleep=fake.sleep)

    monkeypatch.setattr(pipeline, "SensorClock", Patient)
    rt = resolve_config(overrides=[*FAST, "slam.pace=realtime", "slam.threads=2"])
    summary = run_slam(synth_frames, tmp_path / "rt", rt, progress=False)
    assert summary.dropped == 0 and summary.tracked == 16
    assert sum(fake.slept) == pytest.approx(15 / 30, rel=0.01)  # it waited for each frame
    offline = resolve_config(overrides=[*FAST, "slam.threads=2"])
    run_slam(synth_frames, tmp_path / "off", offline, progress=False)
    assert (tmp_path / "rt" / "traj.txt").read_text() == (tmp_path / "off" / "traj.txt").read_text()


@pytest.mark.slow
def test_realtime_checkpoints_are_written_behind_tracking_and_resume(
    synth_frames, tmp_path, monkeypatch
):
    """A periodic checkpoint at the sensor's rate never waits for the map (that stopped
    the camera's frames for 0.3-0.45 s on fr1/rpy): the map's state is taken when it
    arrives and the file is written by a thread. What it wrote resumes."""
    import shutil
    import threading

    from nidtools.slam.run.checkpoint import load_checkpoint
    from nidtools.slam.system import SlamSystem

    _with_clock_speed(monkeypatch, 0.5)
    waits: list[int] = []
    state = SlamSystem.state

    def waiting_state(self, map_state=None):
        waits.append(len(self.poses))
        return state(self, map_state)

    monkeypatch.setattr(SlamSystem, "state", waiting_state)
    behind: list[int] = []
    save = pipeline._SlamRun._save

    def spy(self, st, T_out_world, has_map):
        save(self, st, T_out_world, has_map)
        if threading.current_thread().name == "nid-checkpoint":
            behind.append(len(st.poses))
            shutil.copy(self.ckpt_path, tmp_path / f"behind-{len(st.poses)}.pt")

    monkeypatch.setattr(pipeline._SlamRun, "_save", spy)
    cfg = resolve_config(
        overrides=[*FAST, "slam.pace=realtime", "slam.threads=2", "slam.checkpoint_every=4"]
    )
    summary = run_slam(synth_frames, tmp_path / "rt", cfg, progress=False)
    assert behind and all(n < 16 for n in behind)  # written mid-run, by the thread
    assert waits == [summary.tracked]  # the only wait for the map: the last checkpoint
    first = tmp_path / f"behind-{behind[0]}.pt"
    assert len(load_checkpoint(first)["state"]["poses"]) == behind[0]
    monkeypatch.undo()
    out = tmp_path / "resumed"
    out.mkdir()
    shutil.copy(first, out / "ckpt.pt")
    offline = resolve_config(overrides=[*FAST, "slam.threads=1"])
    resumed = run_slam(synth_frames, out, offline, resume=out / "ckpt.pt", progress=False)
    assert resumed.tracked == 16 - behind[0]
    assert len(read_tum_trajectory(out / "traj.txt")) == 16
