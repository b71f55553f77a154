"""``slam.pace: realtime``: frames as a live sensor delivers them; what tracking and
mapping cannot keep up with is dropped and said so."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

import nidtools.slam.pipeline as pipeline
from nidtools.config import resolve_config
from nidtools.slam import run_slam
from nidtools.slam.pace import SensorClock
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


@pytest.mark.slow
def test_realtime_that_keeps_up_tracks_every_frame_as_offline_does(
    synth_frames, tmp_path, monkeypatch
):
    """A slow camera (a tenth of the recording's speed): no frame is dropped, and the
    trajectory is the offline run's (tracking never reads the map, whose rounds may drop)."""
    _with_clock_speed(monkeypatch, 0.1)
    t0 = time.perf_counter()
    rt = resolve_config(overrides=[*FAST, "slam.pace=realtime", "slam.threads=2"])
    summary = run_slam(synth_frames, tmp_path / "rt", rt, progress=False)
    assert summary.dropped == 0 and summary.tracked == 16
    assert time.perf_counter() - t0 >= 15 / 30 * 10 * 0.9  # it waited for the frames
    offline = resolve_config(overrides=[*FAST, "slam.threads=2"])
    run_slam(synth_frames, tmp_path / "off", offline, progress=False)
    assert (tmp_path / "rt" / "traj.txt").read_text() == (tmp_path / "off" / "traj.txt").read_text()
