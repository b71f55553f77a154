"""Segmenter backends come from one registry, each with its settings' config class beside
it; the config module knows none of them."""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass

import numpy as np
import pytest
import yaml

from nidtools.config import Share, config_to_yaml, resolve_config
from nidtools.errors import ConfigError
from nidtools.preprocess import segmenter as seg
from nidtools.preprocess.segmentation import Segmentation, SegmenterBackend


@dataclass
class HalfConfig:
    """``preprocess.half``: the share of the frame, from the left, that is dynamic."""

    share: Share = 0.5


class Half:
    name, class_names, model_path, model_sha256 = "half", (), "", ""

    def __init__(self, share: float):
        self.share = share

    def __call__(self, color_rgb, name):
        mask = np.zeros(color_rgb.shape[:2], bool)
        mask[:, : round(color_rgb.shape[1] * self.share)] = True
        return Segmentation(mask, np.zeros(0))


def _register(monkeypatch) -> None:
    module = types.ModuleType("my_backend")
    module.BACKEND = SegmenterBackend(  # type: ignore[attr-defined]
        HalfConfig, lambda settings, cfg, root, undistorter, threads: Half(settings.share)
    )
    monkeypatch.setitem(sys.modules, "my_backend", module)
    monkeypatch.setitem(seg.BACKENDS, "half", "my_backend:BACKEND")


def test_a_new_backend_is_one_module_and_one_entry_with_its_own_settings(monkeypatch, tmp_path):
    _register(monkeypatch)
    config = resolve_config(overrides=["preprocess.segmenter=half", "preprocess.half.share=0.25"])
    out = seg.build_segmenter(config.preprocess, tmp_path)(np.zeros((4, 8, 3), np.uint8), "f")
    assert out.mask[:, :2].all() and not out.mask[:, 2:].any()
    # Its section is checked by its class, and stored whole beside the others.
    with pytest.raises(ConfigError, match=r"^preprocess\.half\.share = 2\.0 is out of range"):
        seg.with_segmenter_configs(resolve_config(overrides=["preprocess.half.share=2"]))
    stored = yaml.safe_load(config_to_yaml(seg.with_segmenter_configs(config)))["preprocess"]
    assert stored["half"] == {"share": 0.25}
    assert stored["yolo"]["conf_threshold"] == 0.25 and stored["masks"]["dynamic"] == "nonzero"


def test_a_section_no_backend_owns_is_an_unknown_key():
    config = resolve_config(overrides=["preprocess.yollo.conf_threshold=0.3"])
    with pytest.raises(ConfigError, match=r"unknown config key 'preprocess\.yollo'.*'yolo'"):
        seg.with_segmenter_configs(config)
    config = resolve_config(overrides=["preprocess.yolo.conf_treshold=0.3"])
    with pytest.raises(ConfigError, match=r"unknown config key 'preprocess\.yolo\.conf_treshold'"):
        seg.with_segmenter_configs(config)


def test_an_unknown_backend_names_the_known_ones(tmp_path):
    with pytest.raises(ConfigError, match=r"preprocess\.segmenter: 'maskrcnn' is not a segmenter"):
        seg.with_segmenter_configs(resolve_config(overrides=["preprocess.segmenter=maskrcnn"]))
    cfg = resolve_config().preprocess
    cfg.segmenter = "nope"
    with pytest.raises(ConfigError, match="known: masks, none, yolo"):
        seg.build_segmenter(cfg, tmp_path)


def test_yolo_without_a_model_is_refused_before_loading_anything(tmp_path):
    cfg = resolve_config(overrides=["preprocess.segmenter=yolo"]).preprocess
    with pytest.raises(ConfigError, match="needs a model"):
        seg.build_segmenter(cfg, tmp_path)
