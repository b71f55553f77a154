"""Dataset layouts are a registry: a layout the library does not know (a folder of
``NNNN.color.png`` / ``NNNN.depth.png`` pairs with a ``camera.json``, written here) is
detected, opened and preprocessed after one ``register_layout`` call."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import nidtools.datasets as datasets
from nidtools.camera import PinholeCamera
from nidtools.config import DatasetConfig, resolve_config
from nidtools.datasets import DatasetLayout, detect_layout, open_sequence
from nidtools.datasets.base import FrameRecord, RGBDSequence, select
from nidtools.errors import ConfigError
from nidtools.preprocess import run_preprocess


def _open_pairs(root: Path, cfg: DatasetConfig) -> RGBDSequence:
    cam = json.loads((root / "camera.json").read_text())
    camera = PinholeCamera(cam["w"], cam["h"], cam["f"], cam["f"], cam["w"] / 2, cam["h"] / 2)
    colors = sorted(root.glob("*.color.png"))
    records = [
        FrameRecord(k / 30, p, p.with_name(p.name.replace(".color", ".depth")), None, p.stem)
        for k, p in enumerate(colors)
    ]
    return RGBDSequence(
        root, "pairs", select(records, cfg.start, cfg.end, cfg.stride), camera, 1000.0
    )


LAYOUT = DatasetLayout(
    name="pairs",
    matches=lambda root: (root / "camera.json").is_file(),
    open=_open_pairs,
    expected="NNNN.color.png + NNNN.depth.png + camera.json (pairs)",
)


def _pairs_folder(root: Path, n: int = 3) -> Path:
    root.mkdir()
    (root / "camera.json").write_text(json.dumps({"w": 64, "h": 48, "f": 50.0}))
    rng = np.random.default_rng(0)
    for k in range(n):
        cv2.imwrite(str(root / f"{k:04d}.color.png"), rng.integers(0, 255, (48, 64, 3), np.uint8))
        cv2.imwrite(str(root / f"{k:04d}.depth.png"), np.full((48, 64), 1500, np.uint16))
    return root


def test_a_registered_layout_is_detected_opened_and_preprocessed(tmp_path, monkeypatch):
    monkeypatch.setitem(datasets.LAYOUTS, "pairs", f"{__name__}:LAYOUT")
    root = _pairs_folder(tmp_path / "recording")
    assert detect_layout(root) == "pairs"
    seq = open_sequence(root)
    assert len(seq) == 3 and seq.layout == "pairs"
    np.testing.assert_allclose(seq[0].depth_m, 1.5)
    cfg = resolve_config(overrides=["preprocess.segmenter=none"])
    summary = run_preprocess(root, tmp_path / "pre", cfg, progress=False)
    assert summary.frames == 3
    # The layout names itself in the no-layout error once registered.
    with pytest.raises(Exception, match=r"camera\.json \(pairs\)"):
        detect_layout(tmp_path)


def test_an_unknown_layout_or_camera_name_is_a_config_error(tmp_path):
    root = _pairs_folder(tmp_path / "recording")
    with pytest.raises(ConfigError, match=r"dataset\.layout: 'pairs' is not a layout"):
        open_sequence(root, DatasetConfig(layout="pairs"))
    with pytest.raises(ConfigError, match=r"dataset\.camera: 'kinect' is not a camera preset"):
        from nidtools.camera import camera_from_config

        camera_from_config(DatasetConfig(camera="kinect"))
