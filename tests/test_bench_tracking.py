"""bench/bench_tracking.py times tracking's parts by wrapping the library's functions by
name: it must keep finding them, and its parts must account for the tracking time."""

from __future__ import annotations

import pytest

from bench.bench_tracking import measure
from nidtools.slam.tracking import tracker as tracking


def test_the_tracking_bench_times_every_part_and_puts_the_library_back(synth_frames):
    motion_mask, of = tracking.motion_mask, tracking.FrameInputs.of
    fig = measure(synth_frames, 8)
    parts = fig["parts_ms"]
    assert fig["frames"] == 7 and fig["tracking_ms"] > 0
    for part in ("masks", "view (pyramid)", "alignment", "motion masks", "lost check"):
        assert parts[part] > 0, part
    # The parts are disjoint: what is left over is small and not negative.
    assert -0.05 * fig["tracking_ms"] <= parts["other"] <= 0.5 * fig["tracking_ms"]
    assert sum(parts.values()) == pytest.approx(fig["tracking_ms"])
    assert tracking.motion_mask is motion_mask and tracking.FrameInputs.of == of
