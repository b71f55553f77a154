"""Geometric motion masks: known answers on planes and boxes, and no harm on static scenes."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.camera import PinholeCamera
from nidtools.config import MotionConfig, resolve_config
from nidtools.slam import run_slam
from nidtools.slam.motion import depth_sigma_m, motion_mask, predict_depth
from nidtools.trajectory import read_tum_trajectory
from tests.slam.conftest import FAST

CAM = PinholeCamera(160, 120, 130.0, 130.0, 79.5, 59.5)


def _pose(t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def test_predicted_depth_of_a_wall_follows_the_camera():
    wall = np.full((120, 160), 2.0, np.float32)
    pred = predict_depth([(wall, _pose())], _pose((0, 0, 0.5)), CAM)
    inner = pred[30:90, 40:120]
    np.testing.assert_allclose(inner[inner > 0], 1.5, atol=1e-5)
    assert (inner > 0).mean() > 0.95
    # Nothing seen there, nothing predicted: looking away from the wall.
    back = _pose()
    back[:3, :3] = np.diag([-1.0, 1.0, -1.0])
    assert not predict_depth([(wall, _pose())], back, CAM).any()


def test_a_box_in_front_of_the_wall_is_found_whole_and_nothing_else():
    wall = np.full((120, 160), 2.5, np.float32)
    frame = wall.copy()
    box = np.zeros_like(wall, dtype=bool)
    box[40:80, 60:100] = True
    frame[box] = 1.2
    mask = motion_mask(frame, _pose(), [(wall, _pose())], CAM, MotionConfig())
    iou = (mask & box).sum() / (mask | box).sum()
    assert iou > 0.9


def test_uncovered_background_and_sensor_noise_are_not_flagged():
    rng = np.random.default_rng(0)
    kf = np.full((120, 160), 2.0, np.float32)
    kf[40:80, 60:100] = 1.0  # a mover the keyframe saw (its mask missed it)
    frame = np.full((120, 160), 2.0, np.float32)  # it walked away: the wall behind shows
    frame += (rng.normal(size=frame.shape) * depth_sigma_m(frame)).astype(np.float32)
    mask = motion_mask(frame, _pose(), [(kf, _pose())], CAM, MotionConfig())
    assert mask.mean() < 0.01


@pytest.mark.slow
def test_on_a_static_scene_motion_masks_change_nothing(synth_frames, tmp_path):
    trajs = []
    for enabled in ("true", "false"):
        cfg = resolve_config(overrides=[*FAST, f"slam.motion.enabled={enabled}", "slam.threads=1"])
        run_slam(synth_frames, tmp_path / enabled, cfg, progress=False, save_masks=True)
        trajs.append(read_tum_trajectory(tmp_path / enabled / "traj.txt").T_world_cam)
    np.testing.assert_array_equal(trajs[0], trajs[1])
    from nidtools.artifacts.masks import read_masks

    frames, codes = read_masks(tmp_path / "true" / "masks.h5")
    assert len(frames) == 16 and (codes == 2).mean() < 0.01
