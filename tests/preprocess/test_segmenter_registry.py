"""Segmenter backends come from one registry; the protocol has a module of its own."""

from __future__ import annotations

import sys
import types
import typing

import numpy as np
import pytest

from nidtools.config import PreprocessConfig, resolve_config
from nidtools.errors import ConfigError
from nidtools.preprocess import segmenter as seg
from nidtools.preprocess.segmentation import Segmentation


def test_every_configurable_segmenter_has_a_backend():
    choices = typing.get_args(typing.get_type_hints(PreprocessConfig)["segmenter"])
    assert set(choices) == set(seg.BACKENDS)


def test_a_new_backend_is_one_module_and_one_entry(monkeypatch, tmp_path):
    module = types.ModuleType("my_backend")

    class Half:
        name, class_names, model_path, model_sha256 = "half", (), "", ""

        def __call__(self, color_rgb, name):
            mask = np.zeros(color_rgb.shape[:2], bool)
            mask[:, : color_rgb.shape[1] // 2] = True
            return Segmentation(mask, np.zeros(0))

    module.make = lambda cfg, root, undistorter, threads: Half()
    monkeypatch.setitem(sys.modules, "my_backend", module)
    monkeypatch.setitem(seg.BACKENDS, "half", "my_backend:make")
    cfg = resolve_config().preprocess
    cfg.segmenter = "half"  # type: ignore[assignment]
    out = seg.build_segmenter(cfg, tmp_path)(np.zeros((4, 6, 3), np.uint8), "f")
    assert out.mask[:, :3].all() and not out.mask[:, 3:].any()


def test_an_unknown_backend_names_the_known_ones(tmp_path):
    cfg = resolve_config().preprocess
    cfg.segmenter = "nope"  # type: ignore[assignment]
    with pytest.raises(ConfigError, match="known: masks, none, yolo"):
        seg.build_segmenter(cfg, tmp_path)


def test_yolo_without_a_model_is_refused_before_loading_anything(tmp_path):
    cfg = resolve_config(overrides=["preprocess.segmenter=yolo"]).preprocess
    with pytest.raises(ConfigError, match="needs a model"):
        seg.build_segmenter(cfg, tmp_path)
