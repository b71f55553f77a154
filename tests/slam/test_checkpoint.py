"""ckpt.pt's state: the codec round-trips, the written-down schema is the real one, and
a resume accepts a checkpoint written before a config key existed."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import torch
import yaml

import nidtools.slam.checkpoint as checkpoint
from nidtools.config import config_to_yaml, resolve_config
from nidtools.slam.checkpoint import (
    MAP_STATE_KEYS,
    SystemState,
    TrackerState,
    decode_state,
    encode_state,
    slam_config_differences,
)
from nidtools.slam.keyframes import Keyframe
from nidtools.slam.posegraph import Edge


def _state() -> SystemState:
    rng = np.random.default_rng(0)
    kf = Keyframe(
        3,
        0.1,
        rng.integers(0, 255, (6, 8, 3), dtype=np.uint8),
        rng.random((6, 8), dtype=np.float32),
        np.eye(4),
        0.25,
        rng.random((6, 8)) > 0.5,
    )
    kf.voxels = np.array([5, 9], np.int64)
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 0.3]
    return SystemState(
        map={k: None for k in MAP_STATE_KEYS} | {"map_rng": {"state": 1}},
        keyframes=[kf],
        poses={3: T, 4: T @ T},
        frame_refs={3: (0, np.eye(4)), 4: (0, T)},
        edges=[Edge(0, 1, T, np.eye(6) * 2)],
        last_tracked=4,
        view_depths={3: np.ones((2, 3), np.float16)},
        view_depth_stride=8,
        tracker=TrackerState(0, T, T @ T),
        last_keyframe_frame=3,
        next_frame=5,
        map_rounds=2,
        finalized=False,
        rng=dict(np.random.default_rng(1).bit_generator.state),
        torch_generator=torch.Generator().manual_seed(2).get_state(),
    )


def _assert_same(a, b, where: str = "state") -> None:
    """Equal values, recursively: arrays and tensors exactly, dataclasses field by field."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            if not f.name.startswith("_"):  # caches
                _assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    else:
        assert a == b and type(a) is type(b), where


def test_the_state_codec_round_trips():
    s = _state()
    _assert_same(s, decode_state(encode_state(s)))


def test_the_comparison_sees_a_swapped_field():
    s = _state()
    back = decode_state(encode_state(s))
    back.tracker = TrackerState(0, s.tracker.velocity, s.tracker.prev)
    with pytest.raises(AssertionError):
        _assert_same(s, back)


def test_the_encoded_state_is_a_copy():
    """Saving must not alias the live arrays the system keeps changing."""
    s = _state()
    enc = encode_state(s)
    s.poses[4][0, 3] = 99.0
    assert float(enc["poses"][4][0, 3]) != 99.0


def test_the_schema_in_the_module_docstring_lists_every_state_key():
    documented = set(
        re.findall(r"^``(\w+)``", checkpoint.__doc__.split("``state`` (")[1], re.MULTILINE)
    )
    assert documented == set(encode_state(_state()))


def test_a_checkpoint_from_before_a_config_key_existed_still_resumes():
    config = resolve_config()
    stored = yaml.safe_load(config_to_yaml(config))
    del stored["slam"]["map"]["kind"]  # keys added after the checkpoint was written
    del stored["slam"]["tracking"]["gate_m"]
    assert slam_config_differences(yaml.safe_dump(stored), config) == []
    stored["slam"]["mapping"]["iters"] = 7  # a real difference is still one
    stored["slam"]["threads"] = 5  # and a resumable one is not
    assert slam_config_differences(yaml.safe_dump(stored), config) == ["slam.mapping.iters"]
