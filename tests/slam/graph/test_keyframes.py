"""Mask-guided keyframe insertion and the coverage/overlap alternation, on constructed cases."""

import numpy as np
import pytest

from nidtools.config import KeyframeConfig
from nidtools.slam.graph.keyframes import (
    Keyframe,
    coverage_voxels,
    needs_keyframe,
    round_kind,
    select_by_coverage,
)

PAPER = KeyframeConfig(
    strategy="mask-guided", tau2=0.6, max_interval=30, max_dynamic_share=0.3, min_static_overlap=0
)
"""The paper's rule alone (no floor on the static overlap)."""
CFG = KeyframeConfig(strategy="mask-guided", tau2=0.6, max_interval=30, max_dynamic_share=0.3)


@pytest.mark.parametrize("overlap", [0.0, 0.2, 0.9])
def test_the_papers_rule_never_inserts_a_frame_60_percent_under_the_mask(overlap):
    assert not needs_keyframe(0.6, overlap, 5, PAPER)


@pytest.mark.parametrize("dynamic", [0.0, 0.3, 0.6, 0.9])
def test_below_the_static_overlap_floor_any_frame_is_inserted(dynamic):
    assert CFG.min_static_overlap == 0.5
    assert needs_keyframe(dynamic, 0.49, 1, CFG)
    # Above the floor the paper's rule decides: a crowded frame stays out.
    assert needs_keyframe(dynamic, 0.51, 1, CFG) == (dynamic + 0.51 < 0.6)


def test_the_floor_changes_nothing_in_a_static_scene():
    for overlap in np.linspace(0, 1, 41):
        assert needs_keyframe(0.0, overlap, 3, CFG) == needs_keyframe(0.0, overlap, 3, PAPER)


def test_a_frame_without_overlap_is_inserted():
    assert needs_keyframe(0.0, 0.0, 1, CFG)
    assert needs_keyframe(0.1, 0.3, 1, CFG)  # 0.4 < 0.6


def test_static_scenes_reduce_to_the_overlap_rule():
    for overlap in np.linspace(0, 1, 21):
        assert needs_keyframe(0.0, overlap, 3, CFG) == (overlap < 0.6)
        assert needs_keyframe(0.0, overlap, 3, KeyframeConfig(strategy="overlap")) == (
            overlap < 0.6
        )


def test_stale_reference_and_baselines():
    assert needs_keyframe(0.1, 0.95, 30, CFG)  # too long without a keyframe
    assert not needs_keyframe(0.5, 0.95, 30, CFG)  # ...but not a frame full of movers
    overlap_only = KeyframeConfig(strategy="overlap", tau2=0.6)
    assert needs_keyframe(0.6, 0.2, 2, overlap_only)  # ignores the mask
    every = KeyframeConfig(strategy="every", every_n=10)
    assert [needs_keyframe(0.0, 0.0, n, every) for n in (9, 10, 11)] == [False, True, True]


def test_alternation_schedule():
    kinds = [round_kind(r, "alternate", 4) for r in range(9)]
    assert kinds == ["coverage", "overlap", "overlap", "overlap"] * 2 + ["coverage"]
    assert {round_kind(r, "overlap", 4) for r in range(9)} == {"overlap"}
    assert {round_kind(r, "coverage", 4) for r in range(9)} == {"coverage"}


def _kf(i, points):
    kf = Keyframe(
        i, float(i), np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32), np.eye(4)
    )
    kf.voxels = coverage_voxels(np.asarray(points, dtype=float))
    return kf


def test_coverage_selection_is_a_greedy_set_cover():
    line = lambda x0, n: [[x0 + 0.2 * k + 0.1, 0.1, 0.1] for k in range(n)]  # noqa: E731
    kfs = [
        _kf(0, line(0.0, 10)),  # voxels 0-9
        _kf(1, line(0.0, 3)),  # 0-2, inside keyframe 0
        _kf(2, line(2.0, 6)),  # 10-15
        _kf(3, line(1.0, 4)),  # 5-8, inside keyframe 0
        _kf(4, line(3.0, 2)),  # 15-16, the newest
    ]
    assert select_by_coverage(kfs, 3) == [0, 2, 4]
    assert select_by_coverage(kfs, 1) == [4]
    assert select_by_coverage(kfs, 10) == [0, 2, 4]  # nothing else adds coverage


def test_overlap_selection_draws_among_the_keyframes_that_see_the_view():
    from nidtools.camera import PinholeCamera
    from nidtools.config import GraphConfig
    from nidtools.geometry import se3_exp
    from nidtools.slam.graph.keyframe_graph import KeyframeGraph
    from nidtools.slam.graph.keyframes import OVERLAP_MARGIN_M, backproject, select_by_overlap

    cam = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)
    graph = KeyframeGraph(cam, KeyframeConfig(), GraphConfig())
    wall = np.full((48, 64), 2.0, np.float32)  # a wall 2 m ahead of every keyframe
    facing = {0, 2, 3, 5}
    for i in range(7):  # the others turned away by 180 degrees
        T = se3_exp(np.r_[0.05 * i, 0.0, 0.0, 0.0, 0.0 if i in facing else np.pi, 0.0])
        graph.keyframes.append(Keyframe(i, float(i), None, wall, T))
    view = backproject(wall, cam, np.eye(4), step=4)
    shares = graph.seen_shares(view, 6)
    want = [
        cam.sees(view, kf.T_world_cam, kf.depth_m, margin_m=OVERLAP_MARGIN_M).mean()
        for kf in graph.keyframes[:6]
    ]
    np.testing.assert_array_equal(shares, want)
    assert {i for i in range(6) if shares[i] > 0.05} == facing
    for seed in range(5):
        chosen = select_by_overlap(view, 7, 3, graph.seen_shares, np.random.default_rng(seed))
        assert len(chosen) == 3 and 6 in chosen  # the newest always, two drawn
        assert set(chosen) - {6} <= facing
    assert select_by_overlap(view, 7, 10, graph.seen_shares, np.random.default_rng(0)) == [
        0, 2, 3, 5, 6,
    ]  # fmt: skip
    assert select_by_overlap(view, 0, 3, graph.seen_shares, np.random.default_rng(0)) == []
