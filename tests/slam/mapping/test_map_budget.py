"""The map has a budget: a runaway track cannot grow it until the machine runs out of
memory. A tracker is made to run away on purpose (every frame 30 cm off its reference,
the reference always the last keyframe, every frame a keyframe, the motion checks off)
and the map must stay within budget."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.artifacts import FramesReader
from nidtools.config import resolve_config
from nidtools.slam.mapping.maps import map_budget_bytes
from nidtools.slam.mapping.maps.grids import GridMap
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking.frontends.dense import DenseFrontend
from tests.helpers.slam_frames import FAST


def _runaway(monkeypatch, step_m: float = 0.3) -> None:
    real = DenseFrontend.track

    def off(self, view, k, T_world_ref, T_world_guess, wide=False):
        res = real(self, view, k, T_world_ref, T_world_guess, wide)
        res.T_ref_cur = res.T_ref_cur.copy()
        res.T_ref_cur[0, 3] += step_m
        res.T_world_cam = T_world_ref @ res.T_ref_cur
        return res

    monkeypatch.setattr(DenseFrontend, "track", off)


def _table_bytes(nmap) -> int:
    """What the map's tables take while mapping: value, gradient, Adam's two moments."""
    return 16 * sum(p.numel() for name, p in nmap.named_parameters() if "table" in name)


def _config(overrides: list[str]):
    return resolve_config(
        overrides=[
            *FAST,
            "slam.keyframes.strategy=every",
            "slam.keyframes.every_n=1",
            # Each keyframe placed off the one before: the error adds up (against the
            # oldest keyframe it would stay 30 cm).
            "slam.tracking.reference=last",
            "slam.tracking.lost.enabled=false",
            "slam.graph.enabled=false",
            *overrides,
        ]
    )


def _frames_and_budget(synth_frames) -> tuple[list, object, float]:
    """The frames, their camera and a budget (MB) of twice what the first frame's box
    takes."""
    with FramesReader(synth_frames) as reader:
        frames = [reader[i] for i in range(len(reader))]
        cam = reader.camera
    first = SlamSystem(cam, resolve_config(overrides=FAST).slam)
    first.process(frames[0])
    assert first.extent.box is not None
    return frames, cam, 2 * GridMap.memory_bytes(first.cfg.map, *first.extent.box) / 1e6


def test_a_runaway_track_stays_within_the_map_budget(synth_frames, monkeypatch):
    _runaway(monkeypatch)
    frames, cam, budget_mb = _frames_and_budget(synth_frames)
    cfg = _config([f"slam.map.max_memory_mb={budget_mb}"])
    system = SlamSystem(cam, cfg.slam)
    assert system.budget_bytes == int(budget_mb * 1e6)
    results = [system.process(f) for f in frames]
    used = _table_bytes(system.map.scene_map())
    assert used <= system.budget_bytes
    assert system.growth_refused > 0 or any("budget" in r.lost for r in results)
    lost = [r for r in results if "budget" in r.lost]
    assert lost  # the view past the budget is not trusted
    # Without the budget the same run grows the map past it.
    wide = _config(["slam.map.max_memory_mb=100000"])
    free = SlamSystem(cam, wide.slam)
    for f in frames:
        free.process(f)
    assert _table_bytes(free.map.scene_map()) > system.budget_bytes


def test_the_default_budget_is_a_quarter_of_memory_at_most_8_gb(monkeypatch):
    import nidtools.memory

    cfg = resolve_config().slam.map
    monkeypatch.setattr(nidtools.memory, "available_memory_bytes", lambda: 16 << 30)
    assert map_budget_bytes(cfg) == 4 << 30
    monkeypatch.setattr(nidtools.memory, "available_memory_bytes", lambda: 256 << 30)
    assert map_budget_bytes(cfg) == 8 << 30
    assert map_budget_bytes(resolve_config(overrides=["slam.map.max_memory_mb=500"]).slam.map) == (
        500_000_000
    )


@pytest.mark.parametrize("extent", [1.0, 4.0])
def test_the_grids_memory_estimate_is_what_the_tables_take(extent):
    cfg = resolve_config().slam.map
    lo, hi = np.zeros(3), np.full(3, extent)
    nmap = GridMap.create(cfg, lo, hi, 0)
    assert GridMap.memory_bytes(cfg, lo, hi) == _table_bytes(nmap)
    assert GridMap.memory_bytes(cfg, *nmap.bounds) == _table_bytes(nmap)  # on the lattice


def test_a_frame_past_the_budget_that_nothing_recovers_goes_no_further(synth_frames, monkeypatch):
    """The runaway track with recovery finding nothing (``FrameTracker._recover`` gives
    None): each frame lost past the budget is no keyframe and is not inpainted, and the
    map stays within budget. Broken by trusting a lost frame (``trusted = True`` in
    ``SlamSystem.process``): it becomes a keyframe."""
    from nidtools.slam.tracking.tracker import FrameTracker

    _runaway(monkeypatch)
    monkeypatch.setattr(FrameTracker, "_recover", lambda self, *a, **k: None)
    frames, cam, budget_mb = _frames_and_budget(synth_frames)
    system = SlamSystem(cam, _config([f"slam.map.max_memory_mb={budget_mb}"]).slam)
    results = [system.process(f) for f in frames]
    unrecovered = [r for r in results if "budget" in r.lost and not r.recovered]
    assert unrecovered, [r.lost for r in results]
    assert all(not r.keyframe and r.inpainted is None for r in unrecovered)
    assert _table_bytes(system.map.scene_map()) <= system.budget_bytes
