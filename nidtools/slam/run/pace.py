"""``slam.pace: realtime``: frames as a live sensor delivers them.

Frame k is delivered ``timestamp_k - timestamp_start`` seconds after the run starts (the
recording's own clock, whatever its rate). When tracking is free it takes the newest frame
delivered by then; the frames in between are dropped, as a live system drops them. When
it is early (tracking faster than the camera), it waits for the next frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np


class SensorClock:
    """When each frame of a recording arrives, from ``start`` (a frame index) on.

    Args:
        timestamps_s: (N,) the frames' timestamps, seconds, increasing.
        start: the frame the run begins with (delivered at once).
        now: a monotonic clock in seconds (``time.perf_counter``; a test's fake).
        sleep: how to wait (``time.sleep``).
    """

    def __init__(
        self,
        timestamps_s: np.ndarray,
        start: int = 0,
        now: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ):
        self.offsets_s = np.asarray(timestamps_s, dtype=np.float64) - float(timestamps_s[start])
        self.start = start
        self._now, self._sleep = now, sleep
        self._t0 = now()

    def elapsed_s(self) -> float:
        return self._now() - self._t0

    def latest(self) -> int:
        """The newest frame delivered by now (at least ``start``)."""
        k = int(np.searchsorted(self.offsets_s, self.elapsed_s(), side="right")) - 1
        return max(k, self.start)

    def wait_for(self, k: int) -> None:
        """Wait until frame ``k`` is delivered."""
        ahead = float(self.offsets_s[k]) - self.elapsed_s()
        if ahead > 0:
            self._sleep(ahead)

    def next_frame(self, done: int, end: int) -> int:
        """The frame to track after frame ``done``: the newest delivered (waiting for
        ``done + 1`` if none is yet), at most ``end`` (one past the last)."""
        if done + 1 >= end:
            return end
        self.wait_for(done + 1)
        return min(max(self.latest(), done + 1), end - 1)


class FrameChoice:
    """``slam.pace: realtime`` with the frames to track fixed in advance, the others
    dropped, whatever this machine's speed: the frames a realtime run tracked (its
    ``log.jsonl``), or every n-th, replayed the same every time (``bench/bench_drops.py``
    measures a tracking change on them). Used as the run's :class:`SensorClock`; every
    frame counts as delivered, so a non-keyframe's round is dropped while mapping is busy.

    Args:
        taken: indices of the frames to track (any order; the first one the run starts
            with is tracked whatever the list says).
    """

    def __init__(self, taken: Sequence[int]):
        self.taken = np.unique(np.asarray(taken, dtype=np.int64))
        self.last = -1
        """The last frame of the recording (set when the run starts)."""

    def __call__(self, timestamps_s: np.ndarray, start: int = 0) -> FrameChoice:
        """The clock of a run over ``timestamps_s`` from ``start`` (SensorClock's call)."""
        self.last = len(timestamps_s) - 1
        return self

    def latest(self) -> int:
        return self.last

    def next_frame(self, done: int, end: int) -> int:
        """The next frame to track after frame ``done``, at most ``end``."""
        later = self.taken[self.taken > done]
        return min(int(later[0]), end) if later.size else end
