"""The front-end registry is the one seam: every entry builds and is a Frontend (each one
tracking, checkpointing and resuming exactly: tests/slam/run/test_slam_run.py)."""

from __future__ import annotations

from nidtools.config import resolve_config
from nidtools.slam.tracking.frontends import FRONTENDS, build_frontend
from nidtools.slam.tracking.frontends.base import Frontend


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
