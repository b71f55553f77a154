"""Shared fixtures: the real data in ../shared (skipped cleanly when absent) and tiny sequences."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from tests.helpers.tiny_sequence import make_tiny_tum

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
DATA = SHARED / "data"
MODEL = SHARED / "models" / "yolov8n-seg_int8.onnx"

FR1_RPY = DATA / "tum" / "rgbd_dataset_freiburg1_rpy_first200"
FR1_XYZ = DATA / "tum" / "rgbd_dataset_freiburg1_xyz_first10"
FR3_WALKING_XYZ = DATA / "tum" / "rgbd_dataset_freiburg3_walking_xyz_3frames"
FR3_HALFSPHERE = DATA / "tum" / "rgbd_dataset_freiburg3_walking_halfsphere_10rgb"
REPLICA_OFFICE0 = DATA / "replica" / "office0"
FR3_GROUNDTRUTH = DATA / "tum" / "fr3_dynamic_groundtruth"
BONN_CROWD = DATA / "bonn" / "rgbd_bonn_crowd_frames206-430"


TUM_DOWNLOAD = "https://cvg.cit.tum.de/data/datasets/rgbd-dataset/download"


REQUIRE_SHARED = os.environ.get("NID_REQUIRE_SHARED") == "1"
"""Set by ``.ci/run``: CI has ``../shared``, so a missing file there is a failure."""


def _need(path: Path, how: str) -> Path:
    """``path``, or a skip (a failure in CI) that says where the data comes from and
    where it goes."""
    if not path.exists():
        where = f"../shared/{path.relative_to(SHARED).as_posix()}"
        message = f"real data not present: {how}, at {where} beside the clone"
        if REQUIRE_SHARED:
            pytest.fail(f"{message} (NID_REQUIRE_SHARED=1: CI must have it)", pytrace=False)
        pytest.skip(message)
    return path


def _tum(name: str, part: str) -> str:
    return f"{part} of TUM RGB-D {name} ({TUM_DOWNLOAD}, file layout kept)"


@pytest.fixture
def fr1_rpy() -> Path:
    return _need(FR1_RPY, _tum("rgbd_dataset_freiburg1_rpy", "the first 200 colour frames"))


@pytest.fixture
def fr1_xyz() -> Path:
    return _need(FR1_XYZ, _tum("rgbd_dataset_freiburg1_xyz", "the first 10 frames"))


@pytest.fixture
def fr3_walking_xyz() -> Path:
    return _need(
        FR3_WALKING_XYZ, _tum("rgbd_dataset_freiburg3_walking_xyz", "3 frames (see the README)")
    )


@pytest.fixture
def fr3_halfsphere() -> Path:
    return _need(
        FR3_HALFSPHERE,
        _tum("rgbd_dataset_freiburg3_walking_halfsphere", "the first 10 colour frames, no depth"),
    )


@pytest.fixture
def replica_office0() -> Path:
    return _need(
        REPLICA_OFFICE0,
        "Replica office0 in NICE-SLAM's layout (its scripts/download_replica.sh fetches it)",
    )


@pytest.fixture
def fr3_groundtruth() -> Path:
    """Full ground-truth files of fr3 walking_xyz/static/rpy/halfsphere, sitting_static."""
    return _need(
        FR3_GROUNDTRUTH,
        _tum("fr3 sitting/walking sequences", "the groundtruth.txt and associations"),
    )


@pytest.fixture(scope="session")
def bonn_crowd() -> Path:
    """Bonn RGB-D Dynamic ``crowd``, colour frames 206-430: people on 30-65% of the view."""
    return _need(
        BONN_CROWD,
        "colour frames 206-430 of Bonn RGB-D Dynamic's rgbd_bonn_crowd "
        "(https://www.ipb.uni-bonn.de/data/rgbd-dynamic-dataset/, TUM layout kept)",
    )


@pytest.fixture(scope="session")
def yolo_model() -> Path:
    return _need(
        MODEL,
        "a YOLOv8n-seg ONNX export (`yolo export model=yolov8n-seg.pt format=onnx int8=True`, "
        "Ultralytics, AGPL weights: never in the repository)",
    )


@pytest.fixture(scope="session")
def synth_frames(tmp_path_factory) -> Path:
    """frames.h5 of a 16-frame static synthetic room at 160x120 (segmenter none)."""
    from tests.helpers.slam_frames import make_frames

    return make_frames(tmp_path_factory.mktemp("slam_seq"))


@pytest.fixture
def tiny_tum(tmp_path: Path) -> Path:
    """A 6-frame TUM-layout sequence (160x120) with exact depth, masks and ground truth."""
    return make_tiny_tum(tmp_path / "tiny")


@pytest.fixture(autouse=True)
def _no_user_models(tmp_path_factory, monkeypatch):
    """Tests never see the user's own model folder or NID_MODEL."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path_factory.mktemp("xdg")))
    monkeypatch.delenv("NID_MODEL", raising=False)


@pytest.fixture(autouse=True)
def _nidtools_logs_propagate():
    """Let caplog see nidtools' warnings even after a CLI test installed its handler."""
    log = logging.getLogger("nidtools")
    log.propagate = True
    log.handlers.clear()
    log.setLevel(logging.INFO)
    yield
