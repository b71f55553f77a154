"""Geometric motion masks: known answers on planes and boxes, and no harm on static scenes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nidtools.camera import PinholeCamera, depth_sigma_m
from nidtools.config import MotionConfig, resolve_config
from nidtools.slam import run_slam
from nidtools.slam.tracking.motion_masks import motion_mask, predict_depth, warp_slack_px
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.slam_frames import FAST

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


def _box_on_wall(cols: slice, box_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(wall, frame, box): a wall at 2.5 m, the frame with a box at ``box_m`` in front
    of it over rows 40-79 and ``cols``, and the box's pixels."""
    wall = np.full((120, 160), 2.5, np.float32)
    frame = wall.copy()
    box = np.zeros_like(wall, dtype=bool)
    box[40:80, cols] = True
    frame[box] = box_m
    return wall, frame, box


def test_a_box_in_front_of_the_wall_is_found_whole_and_nothing_else():
    wall, frame, box = _box_on_wall(slice(60, 100), 1.2)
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


def test_near_geometry_no_keyframe_looked_at_is_not_flagged():
    # The camera moved 0.3 m right of the keyframe; a static box at 1 m stands at the
    # frame's right border, in front of the wall the keyframe saw there, but through
    # parallax: the keyframe's image ends before the box (it lands 39 px further right
    # in the keyframe, the wall behind it 16 px), so the keyframe never looked at it.
    wall, frame, box = _box_on_wall(slice(122, 144), 1.0)
    moved = _pose((0.3, 0.0, 0.0))
    assert not motion_mask(frame, moved, [(wall, _pose())], CAM, MotionConfig()).any()
    # Without the test, the box stands in front of the prediction: a mover.
    found = motion_mask(frame, moved, [(wall, _pose())], CAM, MotionConfig(seeds_in_view=False))
    assert (found & box).sum() > 0.8 * box.sum()
    # Where the keyframe did look (the box 40 px further left), it is flagged as before.
    _, left, _ = _box_on_wall(slice(82, 104), 1.0)
    mover = motion_mask(left, moved, [(wall, _pose())], CAM, MotionConfig())
    assert mover[40:80, 82:104].mean() > 0.8 and not mover[:, 120:].any()


def test_a_step_smaller_than_the_margin_floor_is_not_a_mover():
    """Near the sensor the noise model allows millimetres, so the floor
    ``min_margin_m`` (6 cm) decides there: a box 4 cm proud of a wall at 0.8 m (3 sigma
    of two depths' noise is 1.1 cm) is no mover, one 9 cm proud is. Broken by dropping
    the floor (``tau = k sigma`` alone): the 4 cm step is flagged whole."""
    wall = np.full((120, 160), 0.8, np.float32)
    for step, flagged in ((0.04, False), (0.09, True)):
        frame = wall.copy()
        frame[40:80, 60:100] = 0.8 - step
        mask = motion_mask(frame, _pose(), [(wall, _pose())], CAM, MotionConfig())
        assert bool(mask[40:80, 60:100].mean() > 0.9) == flagged and not mask[:, :50].any()


def test_far_surfaces_need_a_margin_that_grows_with_their_depth():
    """``margin_ratio`` (the ``bonn`` preset's 3% of the predicted depth): a wall at
    3.5 m seen 8 cm nearer than a keyframe predicted (the Bonn sensor's far wall under a
    pose 1-2 deg off) is not a mover, a person 40 cm in front of it is. Broken by
    ``margin_ratio=0``: the wall's patch is flagged (the noise model allows 8.3 cm at
    3.5 m, the patch 8.6)."""
    wall = np.full((120, 160), 3.5, np.float32)
    frame = wall.copy()
    frame[10:50, 10:150] = 3.5 - 0.086  # a wall patch, slightly off
    frame[60:110, 60:100] = 3.1  # a person
    bonn = MotionConfig(margin_ratio=0.03)
    mask = motion_mask(frame, _pose(), [(wall, _pose())], CAM, bonn)
    assert mask[65:105, 65:95].all() and not mask[10:50].any()
    off = motion_mask(frame, _pose(), [(wall, _pose())], CAM, MotionConfig(margin_ratio=0.0))
    assert off[15:45, 20:140].mean() > 0.9


def test_a_region_grows_from_its_seeds_over_the_whole_mover():
    """A mover leaning back from its seeds: a slab 15 cm in front of a wall at 2.5 m at
    one end, touching it at the other. Only its near 60% is in front by the threshold
    (6 cm: the seeds); the growth goes on over its continuous depth to where it is in
    front by ``weak_ratio`` of that (2.1 cm). Broken by ``grow_steps=0`` (the seeds
    alone): 30% of the slab is missed."""
    wall = np.full((120, 160), 2.5, np.float32)
    frame = wall.copy()
    cols = np.arange(40, 120)
    frame[30:90, 40:120] = (2.35 + 0.15 * (cols - 40) / 80)[None, :].astype(np.float32)
    mover = np.zeros_like(wall, dtype=bool)
    mover[30:90, 40:108] = True  # in front by 2.1 cm or more
    cfg = MotionConfig(margin_ratio=0.0)
    mask = motion_mask(frame, _pose(), [(wall, _pose())], CAM, cfg)
    seeds = motion_mask(frame, _pose(), [(wall, _pose())], CAM, replace(cfg, grow_steps=0))
    iou = (mask & mover).sum() / (mask | mover).sum()
    assert iou > 0.9 and not mask[:, :36].any() and not mask[:, 112:].any()
    assert (seeds & mover).sum() < 0.75 * mover.sum()


def _cluttered(shift_px: int = 0) -> np.ndarray:
    """A wall at 2.5 m with boxes at 1.4-1.8 m (a desk's clutter), moved ``shift_px``
    to the right: what a warp that is off by that much predicts."""
    depth = np.full((120, 160), 2.5, np.float32)
    for i, (v, u) in enumerate([(20, 20), (20, 90), (70, 40), (70, 110)]):
        depth[v : v + 30, u + shift_px : u + shift_px + 30] = 1.4 + 0.1 * i
    return depth


def test_warp_slack_is_the_image_motion_of_the_rotation_over_part_of_a_frame():
    cfg = MotionConfig(slide_frames=0.75)
    assert warp_slack_px(np.eye(4), CAM, cfg) == 0.0
    a = np.radians(4.0)  # fr1/rpy turns 2-5 degrees a frame
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[:3, 3] = [0.3, 0.0, 0.0]  # translation does not count
    assert warp_slack_px(T, CAM, cfg) == pytest.approx(a * 0.75 * CAM.fx)


def test_a_misaligned_warp_flags_edges_only_without_slack():
    frame = _cluttered(shift_px=0)
    off = _cluttered(shift_px=6)  # keyframe predicts the boxes 6 px off (full resolution)
    cfg = MotionConfig()
    assert motion_mask(frame, _pose(), [(off, _pose())], CAM, cfg).mean() > 0.02
    # With the slack of a fast turn, every box edge finds its prediction nearby.
    assert not motion_mask(frame, _pose(), [(off, _pose())], CAM, cfg, slack_px=10.0).any()


def test_with_slack_a_real_mover_is_still_found_whole():
    kf = _cluttered()
    frame = kf.copy()
    person = np.zeros_like(kf, dtype=bool)
    person[55:115, 65:100] = True  # stands in front of the wall and a box
    frame[person] = 1.0
    mask = motion_mask(frame, _pose(), [(kf, _pose())], CAM, MotionConfig(), slack_px=10.0)
    iou = (mask & person).sum() / (mask | person).sum()
    assert iou > 0.85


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


def test_after_a_lost_frame_the_held_guess_masks_nothing(synth_frames, monkeypatch):
    """After a lost frame the motion model holds a guess, here 10 cm and 8 deg off: seen
    from it, the static room itself looks moved (half of it flagged), so no motion mask
    is made from it; the frame is tracked with its background, the check at the tracked
    pose still runs."""
    from nidtools.artifacts.frames import FramesReader
    from nidtools.geometry import so3_exp
    from nidtools.slam.system import SlamSystem
    from nidtools.slam.tracking import tracker as tracking

    cfg = resolve_config(overrides=FAST)
    masked_at: list[tuple[np.ndarray, float]] = []

    def recorded(measured, T, *args, **kwargs):
        found = motion_mask(measured, T, *args, **kwargs)
        masked_at.append((T.copy(), float(found.mean())))
        return found

    with FramesReader(synth_frames) as reader:
        system = SlamSystem(reader.camera, cfg.slam)
        for i in range(6):
            system.process(reader[i])
        motion = system.tracker.motion
        off = np.eye(4)
        off[:3, :3] = so3_exp(np.array([0.0, np.radians(8.0), 0.0]))
        off[0, 3] = 0.1
        motion.prev, motion.velocity, motion.lost_run = motion.prev @ off, np.eye(4), 2
        held = motion.predict()
        tracker = system.tracker
        views = tracker._motion_views(tracker.ref_keyframe)
        measured = tracking.FrameInputs.of(reader[6], True).measured
        from_held = motion_mask(measured, held, views, reader.camera, cfg.slam.motion, 0.0)
        assert from_held.mean() > 0.3  # what the held guess would have masked
        monkeypatch.setattr(tracking, "motion_mask", recorded)
        res = system.process(reader[6])
        truth = reader[6].T_world_cam
    assert masked_at and not any(np.allclose(T, held) for T, _ in masked_at)
    assert not res.lost
    assert np.linalg.norm(res.T_world_cam[:3, 3] - truth[:3, 3]) < 0.01
