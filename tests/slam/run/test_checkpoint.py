"""ckpt.pt's state: the codec round-trips, the written-down schema is the real one, and
a resume accepts a checkpoint written before a config key existed."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
import yaml

import nidtools.slam.run.checkpoint as checkpoint
from nidtools.config import config_to_yaml, resolve_config
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.graph.posegraph import Edge
from nidtools.slam.run.checkpoint import (
    decode_state,
    encode_state,
    slam_config_differences,
)
from nidtools.slam.state import MAP_STATE_KEYS, SystemState
from nidtools.slam.tracking.motion_model import TrackerState
from tests.helpers.state import assert_same_state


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


def _pixels_of(s: SystemState):
    """The keyframes' pixels as a frames file would give them, by frame index."""
    by_frame = {kf.frame: kf for kf in s.keyframes}

    def pixels(index: int, dynamic):
        kf = by_frame[index]
        np.testing.assert_array_equal(dynamic, kf.dynamic)  # the mask comes back first
        return kf.color_rgb, kf.depth_m

    return pixels


def test_the_state_codec_round_trips():
    s = _state()
    assert_same_state(s, decode_state(encode_state(s), _pixels_of(s)))


def test_keyframes_are_stored_by_frame_index_with_packed_masks():
    s = _state()
    (kf,) = encode_state(s)["keyframes"]
    assert "color_rgb" not in kf and "depth_m" not in kf
    assert kf["dynamic"].dtype == torch.uint8 and kf["dynamic"].numel() == 8 + 6
    with pytest.raises(ValueError, match="frames file"):
        decode_state(encode_state(s), None)


@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (480, 640), (7, 9)])
def test_a_packed_mask_unpacks_to_itself(shape):
    mask = np.random.default_rng(0).random(shape) > 0.5
    back = checkpoint.unpack_mask(checkpoint.pack_mask(mask))
    assert back.dtype == bool
    np.testing.assert_array_equal(back, mask)


def test_keyframes_come_back_from_the_frames_file_bit_for_bit(tmp_path):
    """Decoded from the frames file, every keyframe's colour, depth (measured, its mask's
    pixels 0) and mask are the live system's, on a sequence with people in it."""
    from nidtools.artifacts.frames import FramesReader
    from nidtools.slam.system import SlamSystem
    from tests.helpers.slam_frames import FAST, make_frames

    frames = make_frames(tmp_path, frames=8, actors=2)
    cfg = resolve_config(
        overrides=[*FAST, "slam.keyframes.strategy=every", "slam.keyframes.every_n=2"]
    )
    with FramesReader(frames) as reader:
        system = SlamSystem(reader.camera, cfg.slam)
        try:
            for i in range(8):
                system.process(reader[i])
            live = system.state()
        finally:
            system.close()
        back = decode_state(encode_state(live), checkpoint.keyframe_pixels(reader))
    assert len(live.keyframes) >= 3 and any(kf.dynamic is not None for kf in live.keyframes)
    assert_same_state(live.keyframes, back.keyframes)


def test_the_comparison_sees_a_swapped_field():
    s = _state()
    back = decode_state(encode_state(s), _pixels_of(s))
    back.tracker = TrackerState(0, s.tracker.velocity, s.tracker.prev)
    with pytest.raises(AssertionError):
        assert_same_state(s, back)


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
