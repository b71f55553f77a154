"""The camera's three motions: hand-held (unchanged), fast rotation, closed loop."""

import numpy as np
import pytest
import yaml

from nidtools.config import SynthConfig, resolve_config
from nidtools.synth.render import Renderer
from nidtools.synth.scene import CAMERA_START, build_scene, camera_path
from nidtools.synth.sensor import exact_depth
from nidtools.synth.sequence import synth_camera
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.cli import assert_one_line_error, run_nid

# Poses of the hand-held path as it was before camera_motion existed (rows 0-2 of
# T_world_cam, seeds 0 and 3 at t = 0, 1.7 and 4.9 s): the default must not change.
HANDHELD_REFERENCE = {
    0: [
        [
            [0.105077451511993, -0.075017747834652, 0.991630509158306, -2.178832560087702],
            [-0.989298479705248, -0.109387549969393, 0.096555072184631, -0.122971291428165],
            [0.101228687814426, -0.99116431605537, -0.085709108861657, 1.317101094887617],
        ],
        [
            [0.126402579961133, -0.214052169883894, 0.96860934145153, -1.820521735173904],
            [-0.98868111661131, 0.052370253161712, 0.140595185692798, -0.288064084567755],
            [-0.080821020999388, -0.975417359468128, -0.205009603221024, 1.439373627702299],
        ],
        [
            [0.117471136447694, -0.254441691038817, 0.959927058667998, -2.046820355586914],
            [-0.988800842602557, -0.11956723085258, 0.089311650834141, 0.222864393740278],
            [0.092051212757688, -0.959668225569417, -0.265637856982558, 1.568249211984414],
        ],
    ],
    3: [
        [
            [-0.136480467492433, -0.294179734189628, 0.945955266376358, -1.720058487298987],
            [-0.98676190332572, 0.124810240063224, -0.103553609885715, 0.192714211609198],
            [-0.087601530454948, -0.947565664198255, -0.307319514340484, 1.567556960419835],
        ],
        [
            [0.044223136894461, -0.141139024934196, 0.989001562083619, -1.954900961020362],
            [-0.994483246629888, -0.100475278253303, 0.030129564092416, -0.330190760155888],
            [0.095117749845607, -0.984877908220377, -0.144803727727441, 1.425178486329138],
        ],
        [
            [-0.247784290271942, -0.19665003469859, 0.94864730503358, -2.178135430002278],
            [-0.965545479107406, 0.130505632198295, -0.225144859456691, 0.34933631570659],
            [-0.079529071852248, -0.971749475851449, -0.222211797420284, 1.354399366775483],
        ],
    ],
}
FPS = 30.0


def _angular_speed_deg_s(poses: np.ndarray, fps: float) -> np.ndarray:
    """(N-1,) rotation angle between consecutive poses times fps, deg/s."""
    R = poses[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return np.rad2deg(np.arccos(cos)) * fps


def _box_distance(box, points: np.ndarray) -> np.ndarray:
    """(N,) distance of ``points`` (N, 3) to a box's surface; negative would be inside
    a solid box (or outside the room)."""
    q = (points - box.center) @ box.R  # box frame
    if box.inside:
        return np.min(box.half - np.abs(q), axis=1)
    outside = np.linalg.norm(np.maximum(np.abs(q) - box.half, 0), axis=1)
    inside = np.minimum(np.max(np.abs(q) - box.half, axis=1), 0)
    return outside + inside


def _assert_rotations(poses: np.ndarray) -> None:
    R = poses[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(poses[:, 3], np.broadcast_to([0, 0, 0, 1.0], (len(poses), 4)))


# ----------------------------------------------------------------------------- handheld
@pytest.mark.parametrize("seed", [0, 3])
def test_handheld_is_unchanged_and_the_default(seed):
    times = np.array([0.0, 1.7, 4.9])
    poses = camera_path(SynthConfig(seed=seed), times)
    np.testing.assert_allclose(poses[:, :3], HANDHELD_REFERENCE[seed], rtol=0, atol=1e-12)
    explicit = camera_path(SynthConfig(seed=seed, camera_motion="handheld"), times)
    np.testing.assert_array_equal(poses, explicit)


# ----------------------------------------------------------------------------- rotation
def test_rotation_turns_fast_in_place_like_fr1_rpy():
    long = camera_path(SynthConfig(camera_motion="rotation"), np.arange(1800) / FPS)  # 60 s
    _assert_rotations(long)
    speed = _angular_speed_deg_s(long, FPS)
    assert 40 <= speed.mean() <= 60 and 120 <= speed.max() <= 190
    # Only a few cm of translation about the start, along each axis.
    offset = np.abs(long[:, :3, 3] - CAMERA_START).max(axis=0)
    assert (offset > 0.025).all() and (offset <= 0.045).all()
    # Yaw and pitch of the viewing axis, roll of the image's x axis from the horizontal.
    z_axis, x_axis = long[:, :3, 2], long[:, :3, 0]
    yaw = np.rad2deg(np.arctan2(z_axis[:, 1], z_axis[:, 0]))
    pitch = np.rad2deg(np.arcsin(z_axis[:, 2]))
    roll = np.rad2deg(np.arcsin(-x_axis[:, 2] / np.linalg.norm(x_axis[:, :2], axis=1)))
    assert 28 < np.abs(yaw).max() <= 36
    assert -34 < pitch.min() < -25 and 0 < pitch.max() < 10  # about 12 deg down +- 21
    assert 18 < np.abs(roll).max() <= 30
    # Each 200-frame sequence (the synth-rotation preset) has fr1/rpy-like speeds.
    for seed in (0, 1, 2):
        poses = camera_path(SynthConfig(seed=seed, camera_motion="rotation"), np.arange(200) / FPS)
        speed = _angular_speed_deg_s(poses, FPS)
        assert 40 <= speed.mean() <= 60 and 120 <= speed.max() <= 190, seed
    # camera_speed scales how fast it turns.
    fast = camera_path(
        SynthConfig(camera_motion="rotation", camera_speed=2.0), np.arange(900) / FPS
    )
    assert _angular_speed_deg_s(fast, FPS).mean() == pytest.approx(2 * speed.mean(), rel=0.35)


def test_rotation_view_stays_on_the_room():
    cfg = SynthConfig(camera_motion="rotation", width=80, height=60, actors=0, noise=False)
    scene = build_scene(cfg)
    renderer = Renderer(scene, synth_camera(cfg))
    times = np.arange(0, 200, 20) / FPS
    for t, T in zip(times, camera_path(cfg, times), strict=True):
        view = renderer.render(T, float(t))
        depth = exact_depth(view.static_depth_m, cfg.min_range_m, cfg.max_range_m)
        assert (depth > 0).mean() >= 0.85
        ceiling = (view.static_box == 0) & (view.static_face == 5)
        assert ceiling.mean() < 0.5


# --------------------------------------------------------------------------------- loop
@pytest.mark.parametrize(("frames", "fps"), [(600, 30.0), (137, 30.0), (50, 15.0)])
def test_loop_closes_exactly_for_any_length(frames, fps):
    cfg = SynthConfig(camera_motion="loop", frames=frames, fps=fps)
    duration = frames / fps
    poses = camera_path(cfg, np.array([0.0, duration, 2 * duration]))
    np.testing.assert_allclose(poses[1], poses[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(poses[2], poses[0], rtol=0, atol=1e-9)
    # The start is CAMERA_START's floor position, looking at the table side (+x).
    np.testing.assert_allclose(poses[0, :2, 3], CAMERA_START[:2], atol=1e-12)
    assert poses[0, 0, 2] > 0.8


def test_loop_is_a_long_smooth_lap_at_walking_speed():
    cfg = SynthConfig(camera_motion="loop", frames=600)
    poses = camera_path(cfg, np.arange(601) / FPS)  # frame 600 is frame 0 again
    _assert_rotations(poses)
    eyes = poses[:, :3, 3]
    steps = np.linalg.norm(np.diff(eyes, axis=0), axis=1)
    length = steps.sum()
    assert 6.0 < length < 7.5
    speed = steps * FPS
    assert 0.25 <= speed.mean() <= 0.4 and speed.max() < 1.2 * speed.mean()
    # Smooth: no jumps of direction or speed between frames.
    assert np.abs(np.diff(speed)).max() < 0.01
    assert _angular_speed_deg_s(poses, FPS).max() < 60
    # It goes around: the eye spans the free half of the room, the view sweeps sideways.
    assert np.ptp(eyes[:, 0]) > 1.2 and np.ptp(eyes[:, 1]) > 2.0
    yaw = np.rad2deg(np.arctan2(poses[:, 1, 2], poses[:, 0, 2]))
    assert yaw.min() < -40 and yaw.max() > 40
    assert np.ptp(eyes[:, 2]) < 0.3


@pytest.mark.parametrize("seed", [0, 1])
def test_loop_keeps_away_from_every_box(seed):
    cfg = SynthConfig(camera_motion="loop", frames=600, seed=seed, actors=0)
    scene = build_scene(cfg)
    eyes = camera_path(cfg, np.arange(600) / FPS)[:, :3, 3]
    for box in scene.boxes:
        assert _box_distance(box, eyes).min() >= 0.5, box.name


def test_loop_frames_have_valid_depth():
    cfg = SynthConfig(
        camera_motion="loop", frames=600, width=160, height=120, actors=0, noise=False
    )
    scene = build_scene(cfg)
    renderer = Renderer(scene, synth_camera(cfg))
    times = np.arange(0, 600, 75) / FPS  # 8 views around the lap
    for t, T in zip(times, camera_path(cfg, times), strict=True):
        view = renderer.render(T, float(t))
        depth = exact_depth(view.depth_m, cfg.min_range_m, cfg.max_range_m)
        assert (depth > 0).mean() >= 0.85, t
        assert (view.static_box > 0).mean() > 0.05, t  # furniture in every view


# ------------------------------------------------------------------------ determinism
@pytest.mark.parametrize("motion", ["rotation", "loop"])
def test_motion_is_deterministic_in_the_seed(motion):
    times = np.arange(0, 100, 7) / FPS
    a = camera_path(SynthConfig(camera_motion=motion, seed=5), times)
    b = camera_path(SynthConfig(camera_motion=motion, seed=5), times)
    c = camera_path(SynthConfig(camera_motion=motion, seed=6), times)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    # Independent of the actors (the static scene and the path never depend on them).
    d = camera_path(SynthConfig(camera_motion=motion, seed=5, actors=0), times)
    np.testing.assert_array_equal(a, d)


# ------------------------------------------------------------------- presets and CLI
def test_presets_select_the_motion():
    rotation = resolve_config(["synth-rotation"]).synth
    assert (rotation.camera_motion, rotation.actors, rotation.frames) == ("rotation", 0, 200)
    loop = resolve_config(["synth-loop"]).synth
    assert (loop.camera_motion, loop.actors, loop.frames) == ("loop", 0, 600)


def test_cli_motion_option_and_presets(capsys, tmp_path):
    small = ["--frames", "3", "--width", "32", "--height", "24", "-q"]
    out = tmp_path / "loop"
    code, _, err = run_nid(capsys, "synth", out, "--config", "synth-loop", *small)
    assert code == 0, err
    stored = yaml.safe_load((out / "synth.yaml").read_text())["synth"]
    assert stored["camera_motion"] == "loop" and stored["frames"] == 3
    gt = read_tum_trajectory(out / "groundtruth.txt")
    cfg = resolve_config(["synth-loop"], {"synth.frames": 3}).synth
    expected = camera_path(cfg, np.arange(3) / cfg.fps)
    np.testing.assert_allclose(gt.T_world_cam, expected, atol=1e-6)

    out = tmp_path / "rot"
    code, _, err = run_nid(
        capsys, "synth", out, "--config", "synth-loop", "--motion", "rotation", *small
    )
    assert code == 0, err
    assert yaml.safe_load((out / "synth.yaml").read_text())["synth"]["camera_motion"] == "rotation"

    code, _, err = run_nid(capsys, "synth", tmp_path / "bad", "--motion", "loop", *small)
    assert_one_line_error(code, err, "--actors 0")
