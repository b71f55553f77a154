"""A real crowd: Bonn RGB-D Dynamic ``crowd``, where three people walk close past a
hand-held camera and cover 30-66% of the view.

A window of the shared part (its frames 90-139: people on 30-66% of every frame, a frame
lost and recovered) is preprocessed with the shared YOLO model and tracked with the
``bonn`` preset, as ``nid preprocess`` + ``nid slam`` would (tracking only: the poses
do not depend on the map). Its ATE bound sits just above what this code measures, so the
behaviour that holds the track in a crowd fails here when it breaks: the recovery of a
lost frame, keeping a lost frame out of the keyframes and the map, and the final bundle
adjustment on ORB landmarks. Each was broken
on purpose when this was written, with the outcome in its test's docstring. The
reference rule (the oldest near-best keyframe) no longer moves this recording's ATE
(the whole shared part, tracking without the final adjustment: 3.65 cm, 3.69 with the
newest keyframe), so its unit test guards it (``test_keyframe_graph.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from nidtools.artifacts.frames import FramesReader
from nidtools.config import resolve_config
from nidtools.evaluate.alignment import estimate_alignment
from nidtools.evaluate.trajectory_metrics import absolute_errors
from nidtools.preprocess import run_preprocess
from nidtools.slam.run.plan import frames_presets
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking.tracker import FrameTracker
from nidtools.threads import limit_threads

pytestmark = pytest.mark.slow

WINDOW = (90, 140)
"""Frames of the shared part (colour frames 296-345 of the recording)."""

MEASURED_ATE_CM = 1.03
"""ATE RMSE of the window with this code, 2026-12-25 (the bound is 1.25x: 1.29 cm)."""


@pytest.fixture(scope="module")
def crowd(bonn_crowd, yolo_model, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bonn_crowd")
    start, end = WINDOW
    config = resolve_config(
        ["bonn"],
        overrides=[
            f"dataset.start={start}",
            f"dataset.end={end}",
            f"preprocess.yolo.model={yolo_model}",
            "preprocess.segmenter=yolo",
        ],
    )
    run_preprocess(bonn_crowd, out, config, progress=False)
    return out / "frames.h5"


@dataclass
class Outcome:
    ate_cm: float
    lost: dict[int, str] = field(default_factory=dict)
    """Frame -> why it was lost (every lost frame, recovered or not)."""
    recovered: dict[int, str] = field(default_factory=dict)
    unrecovered: list[int] = field(default_factory=list)
    keyframes: list[int] = field(default_factory=list)
    rounds: list[int] = field(default_factory=list)
    """Frames whose mapping round was sent."""
    poses: dict[int, np.ndarray] = field(default_factory=dict)
    gt: dict[int, np.ndarray] = field(default_factory=dict)
    errors_cm: dict[int, float] = field(default_factory=dict)
    """Frame -> its translation error after the SE(3) alignment of the whole window."""
    dynamic: dict[int, float] = field(default_factory=dict)


def track(frames: Path, monkeypatch=None, overrides: tuple[str, ...] = ()) -> Outcome:
    """Track the window with the frames file's presets (``bonn``), tracking only."""
    limit_threads(1)
    cfg = resolve_config(
        frames_presets(frames),
        overrides=[*overrides, "slam.mapping.iters=0", "slam.threads=1"],
    )
    out = Outcome(0.0)
    if monkeypatch is not None:
        send = SlamSystem._send_round

        def recorded(self, frame, *args, **kwargs):
            out.rounds.append(frame.index)
            return send(self, frame, *args, **kwargs)

        monkeypatch.setattr(SlamSystem, "_send_round", recorded)
    with FramesReader(frames) as reader:
        cam = reader.camera.undistorted() if reader.camera.is_distorted else reader.camera
        system = SlamSystem(cam, cfg.slam)
        try:
            for i in range(len(reader)):
                frame = reader[i]
                out.gt[i] = frame.T_world_cam
                result = system.process(frame)
                out.dynamic[i] = float(frame.mask.mean())
                if result.lost:
                    out.lost[i] = result.lost
                    if result.recovered:
                        out.recovered[i] = result.recovered
                    else:
                        out.unrecovered.append(i)
            system.finish_tracking()
        finally:
            system.close()
    out.poses = system.poses
    out.keyframes = [kf.frame for kf in system.keyframes]
    idx = sorted(out.poses)
    T_est = np.stack([out.poses[i] for i in idx])
    T_gt = np.stack([out.gt[i] for i in idx])
    trans_m, _ = absolute_errors(T_gt, estimate_alignment(T_est, T_gt, "se3").apply(T_est))
    out.ate_cm = 100 * float(np.sqrt(np.mean(trans_m**2)))
    out.errors_cm = {i: 100 * float(e) for i, e in zip(idx, trans_m, strict=True)}
    return out


@pytest.fixture(scope="module")
def tracked(crowd) -> Outcome:
    return track(crowd)


def test_the_window_is_a_crowd_with_frames_lost_and_recovered(tracked):
    dynamic = np.array(list(tracked.dynamic.values()))
    assert dynamic.min() > 0.25 and dynamic.max() > 0.6  # people on 30-66% of each frame
    assert tracked.recovered, "no frame was lost and recovered: the window guards nothing"


def test_the_crowd_is_tracked_within_a_tight_ate_bound(tracked):
    assert tracked.ate_cm < 1.25 * MEASURED_ATE_CM, f"ATE {tracked.ate_cm:.2f} cm"
    # Much better is good news, and a sign the bound no longer guards: set MEASURED_ATE_CM.
    assert tracked.ate_cm > 0.5 * MEASURED_ATE_CM, f"ATE {tracked.ate_cm:.2f} cm"


def test_a_recovered_frame_lies_near_the_ground_truth(tracked):
    """The recovered frame (20 here, a jump of 3.9 m/s at first) is placed as well as
    its neighbours: its error after the window's alignment within 1.5x the RMSE (1.4 cm
    when measured; the first, lost estimate was 13 cm off)."""
    for i in tracked.recovered:
        assert tracked.errors_cm[i] < 1.5 * tracked.ate_cm, (i, tracked.errors_cm[i])


@pytest.fixture(scope="module")
def without_recovery(crowd) -> Outcome:
    """The window tracked with ``FrameTracker._recover`` finding nothing, its mapping
    rounds recorded."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(FrameTracker, "_recover", lambda self, *a, **k: None)
        return track(crowd, mp)


def test_ignoring_the_recovery_breaks_the_bound(without_recovery):
    """Broken on purpose, ``FrameTracker._recover`` finding nothing (the lost frame
    keeps the motion model's guess): 1.49 cm, outside the bound."""
    broken = without_recovery
    assert broken.unrecovered
    assert broken.ate_cm > 1.25 * MEASURED_ATE_CM, f"ATE {broken.ate_cm:.2f} cm"


def test_a_lost_frame_is_in_no_keyframe_and_no_mapping_round(without_recovery):
    """With recovery off the lost frame stays lost: it may become no keyframe and send
    no mapping round (it keeps a guessed pose), while every trusted frame after the
    first sends one. Broken by trusting every frame (``trusted = True`` in
    ``SlamSystem.process``): frame 20 sends its round."""
    out = without_recovery
    assert out.unrecovered
    assert not set(out.unrecovered) & set(out.keyframes)
    assert not set(out.unrecovered) & set(out.rounds)
    assert set(out.rounds) == set(out.poses) - set(out.unrecovered)


def test_the_final_bundle_adjustment_holds_the_window_within_the_bound(crowd):
    """The ``bonn`` preset's adjustment of the keyframes on ORB landmarks after the last
    frame (``slam.bundle.at: end``): without it 1.61 cm, outside the bound. (With the
    dense edges at full weight, ``slam.bundle.dense_weight=1``, 1.42: outside too.)"""
    broken = track(crowd, overrides=("slam.bundle.at=none",))
    assert broken.ate_cm > 1.25 * MEASURED_ATE_CM, broken.ate_cm
