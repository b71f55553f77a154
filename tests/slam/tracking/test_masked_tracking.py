"""What lies under the dynamic mask never moves tracking: a frame aligned with and without
a planted moving patch under the same mask gets the same pose, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.artifacts.frames import DETECTION_DTYPE, PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import SynthConfig, resolve_config
from nidtools.geometry import invert_pose, se3_exp
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking.frontends import FRONTENDS
from nidtools.synth.render import Renderer
from nidtools.synth.scene import build_scene, camera_path
from nidtools.synth.sensor import exact_depth
from tests.helpers.slam_frames import FAST

CAM = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)


def _frame(renderer, T, index, patch=False):
    out = renderer.render(T, 0.0)
    color = (np.clip(out.color, 0, 1) * 255).astype(np.uint8)
    depth = exact_depth(out.depth_m, 0.3, 6.0).astype(np.float32)
    mask = np.zeros(depth.shape, bool)
    mask[40:80, 60:110] = True  # a person-sized region of the view
    if patch:  # something that moves on its own: a textured slab 0.8 m away
        rng = np.random.default_rng(index)
        color[45:75, 65:105] = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
        depth[45:75, 65:105] = 0.8 + 0.1 * rng.random((30, 40), dtype=np.float32)
    return PreprocessedFrame(
        index=index, timestamp_s=index / 30.0, name=f"{index:04d}", color_rgb=color,
        depth_raw_m=depth, depth_m=depth, mask_raw=mask, mask=mask, T_world_cam=None,
        detections=np.zeros(0, DETECTION_DTYPE),
    )  # fmt: skip


def _track(frontend: str, frames: list[PreprocessedFrame]) -> list[np.ndarray]:
    cfg = resolve_config(
        overrides=[*FAST, f"slam.tracking.frontend={frontend}", "slam.mapping.first_iters=5"]
    ).slam
    system = SlamSystem(CAM, cfg)
    try:
        return [system.process(f).T_world_cam for f in frames]
    finally:
        system.close()


@pytest.fixture(scope="module")
def renderer():
    return Renderer(build_scene(SynthConfig(actors=0, seed=1)), CAM)


@pytest.mark.parametrize("frontend", sorted(FRONTENDS))
def test_a_patch_under_the_mask_leaves_the_pose_unchanged(renderer, frontend):
    T0 = camera_path(SynthConfig(seed=1), np.array([0.5]))[0]
    T1 = T0 @ se3_exp(np.array([0.02, -0.01, 0.015, 0.01, -0.04, 0.02]))  # 2.5 cm, 2.6 deg
    T2 = T1 @ se3_exp(np.array([0.015, 0.01, -0.01, -0.02, 0.03, 0.01]))
    clean = [_frame(renderer, T, i) for i, T in enumerate((T0, T1, T2))]
    # The patch is in every frame but the first, where it moves from frame to frame.
    planted = [clean[0]] + [_frame(renderer, T, i, patch=True) for i, T in ((1, T1), (2, T2))]
    poses_clean, poses_planted = _track(frontend, clean), _track(frontend, planted)
    for a, b in zip(poses_clean, poses_planted, strict=True):
        np.testing.assert_array_equal(a, b)
    # ... and the pose is the right one, so the test is not of a tracker that never moves.
    err = invert_pose(T0 @ invert_pose(T0) @ T2) @ (
        T0 @ invert_pose(poses_clean[0]) @ poses_clean[2]
    )
    assert np.linalg.norm(err[:3, 3]) < 0.005
