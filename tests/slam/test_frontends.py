"""Each front-end tracks, checkpoints and resumes exactly; the registry is the one seam."""

from __future__ import annotations

import pytest

from nidtools.config import resolve_config
from nidtools.evaluate import evaluate_trajectory
from nidtools.slam import run_slam
from nidtools.slam.frontends import FRONTENDS, build_frontend
from nidtools.slam.frontends.base import Frontend
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.slam_frames import FAST


def test_every_registered_front_end_builds_and_is_a_frontend():
    from nidtools.camera import PinholeCamera

    cam = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)
    for name in FRONTENDS:
        cfg = resolve_config(overrides=[f"slam.tracking.frontend={name}"]).slam.tracking
        frontend = build_frontend(cam, cfg)
        assert getattr(frontend, "name", None) == name
        wanted = {m for m in vars(Frontend) if not m.startswith("_")}
        assert wanted == {"view", "add_keyframe", "clear", "track", "overlap", "relative_pose"}
        for method in wanted:
            assert callable(getattr(frontend, method)), method


#: The default front-end's case is tests/slam/test_slam_run.py's resume test (same frames
#: and config), so it is not run twice.
OTHERS = sorted(set(FRONTENDS) - {resolve_config().slam.tracking.frontend})


@pytest.mark.slow
@pytest.mark.parametrize("name", OTHERS)
def test_a_front_end_tracks_and_a_resumed_run_equals_an_uninterrupted_one(
    name, synth_frames, tmp_path
):
    cfg = resolve_config(overrides=[*FAST, f"slam.tracking.frontend={name}"])
    run_slam(synth_frames, tmp_path / "a", cfg, deterministic=True, progress=False)
    gt = read_tum_trajectory(synth_frames.parent.parent / "seq" / "groundtruth.txt")
    est = read_tum_trajectory(tmp_path / "a" / "traj.txt")
    assert evaluate_trajectory(est, gt, cfg.evaluate).ate_trans_m.rmse < 0.01
    run_slam(synth_frames, tmp_path / "b", cfg, deterministic=True, progress=False, end=7)
    run_slam(
        synth_frames,
        tmp_path / "b",
        cfg,
        resume=tmp_path / "b" / "ckpt.pt",
        deterministic=True,
        progress=False,
    )
    a = (tmp_path / "a" / "traj.txt").read_text().splitlines()
    b = (tmp_path / "b" / "traj.txt").read_text().splitlines()
    assert a == b  # the front-end's caches are rebuilt from the keyframes on resume
