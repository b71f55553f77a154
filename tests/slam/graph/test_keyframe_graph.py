"""The keyframe graph's choices: which loop edges it takes and which keyframe tracks."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import GraphConfig, KeyframeConfig, resolve_config
from nidtools.geometry import invert_pose, rotation_angle_deg, se3_exp
from nidtools.slam.graph.keyframe_graph import KeyframeGraph
from nidtools.slam.tracking.frontends import EdgeMeasurement
from nidtools.slam.tracking.tracker import FrameTracker

CAM = PinholeCamera(320, 240, 300.0, 300.0, 159.5, 119.5)


def _frame(i: int) -> PreprocessedFrame:
    empty = np.zeros((240, 320), bool)
    return PreprocessedFrame(
        i, i / 30, str(i), np.zeros((240, 320, 3), np.uint8), None,
        np.full((240, 320), 2.0, np.float32), None, empty, None, np.zeros(0),
    )  # fmt: skip


def _wall_graph(poses: list[np.ndarray]) -> KeyframeGraph:
    """Keyframes of a wall 2 m in front, at ``poses``."""
    g = KeyframeGraph(CAM, KeyframeConfig(), GraphConfig())
    for i, T in enumerate(poses):
        wall = np.full((240, 320), 2.0, np.float32)
        g.add(_frame(10 * i), wall, T, 0.0, np.zeros((240, 320), bool))
    return g


def _x(m: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = m
    return T


def _gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d = invert_pose(a) @ b
    return float(np.linalg.norm(d[:3, 3])), float(rotation_angle_deg(d[None, :3, :3])[0])


@pytest.mark.parametrize(
    "error, taken",
    [
        (se3_exp(np.array([0.01, 0, 0, 0, 0, 0])), True),  # 1 cm off: a correction
        (se3_exp(np.array([0.12, 0, 0, 0, 0, 0])), False),  # 12 cm: a wrong closure
        (se3_exp(np.array([0, 0, 0, 0, np.radians(6.0), 0])), False),  # 6 deg: wrong too
    ],
)
def test_the_graph_gate_takes_a_small_loop_correction_and_refuses_a_wrong_closure(error, taken):
    """A loop edge that would move the new keyframe more than ``graph.max_correction_*``
    (5 cm, 3 deg) from where tracking put it is a wrong loop closure: it joins no edge
    and moves nothing. Broken by dropping the gate: the 12 cm and 6 deg closures pull
    keyframe 2 away."""
    truth = [_x(0.0), _x(0.05), _x(0.10)]
    g = _wall_graph(truth)
    before = [kf.T_world_cam.copy() for kf in g.keyframes]

    def measure(a, b, guess):
        return EdgeMeasurement(guess @ error, np.eye(6) * 1e4, 0.9)

    moved = g.connect(2, 1, invert_pose(truth[1]) @ truth[2], np.eye(6) * 1e4, measure)
    loops = [e for e in g.edges if (e.i, e.j) == (0, 2)]
    assert bool(loops) is taken and moved is taken
    gap_m, gap_deg = _gap(before[2], g.keyframes[2].T_world_cam)
    if taken:
        assert 1e-4 < gap_m < 0.01  # pulled part of the way towards the loop edge
    else:
        assert gap_m == 0 and gap_deg == 0


def test_the_oldest_near_best_keyframe_is_the_reference():
    """``tracking.reference: oldest``: of the keyframes that see the predicted view
    within ``reference_ratio`` (0.9) of the best, the oldest (it carries the least
    drift). Broken by taking the newest of them (keyframe 2 here) or the best (1)."""
    cfg = resolve_config().slam
    g = _wall_graph([_x(0.0), _x(0.12), _x(0.2), _x(0.8)])
    tracker = FrameTracker(CAM, cfg, None, g, None, lambda: None, None, None)  # type: ignore[arg-type]
    tracker.motion.accept(_x(0.12))
    wall = np.full((240, 320), 2.0, np.float32)
    shares = g.overlaps(wall, _x(0.12))
    best = int(np.argmax(shares))
    assert best == 1 and shares[3] < 0.9 * shares[best] <= min(shares[:3]) < shares[best]
    tracker._choose_reference(wall)
    assert tracker.ref_keyframe == 0
