"""Checkpoints are what they say: another sequence's, or a damaged one, is refused; a rerun
never mixes two runs in one folder."""

from __future__ import annotations

import pytest

from nidtools.artifacts import FramesReader
from nidtools.errors import ArtifactError
from nidtools.slam import run_slam
from nidtools.slam.run.checkpoint import load_checkpoint
from tests.helpers.slam_frames import make_frames

pytestmark = pytest.mark.slow


def test_a_sequence_of_the_same_length_rate_and_size_is_not_this_one(
    synth_frames, fast_config, tmp_path
):
    run_slam(synth_frames, tmp_path / "a", fast_config, progress=False, end=2)
    twin = make_frames(tmp_path / "twin", seed=3)  # 16 frames at 30 Hz, 160x120: other pixels
    with FramesReader(synth_frames) as a, FramesReader(twin) as b:
        assert (a.timestamps_s == b.timestamps_s).all() and len(a) == len(b)
        assert a.content_hashes is not None and b.content_hashes is not None
        assert (a.content_hashes != b.content_hashes).any(axis=1).all()
    with pytest.raises(ArtifactError, match="belongs to another sequence"):
        run_slam(twin, tmp_path / "b", fast_config, resume=tmp_path / "a" / "ckpt.pt")


def test_a_checkpoint_with_damaged_bytes_is_refused(synth_frames, fast_config, tmp_path):
    run_slam(synth_frames, tmp_path / "a", fast_config, progress=False, end=2)
    ckpt = tmp_path / "a" / "ckpt.pt"
    data = bytearray(ckpt.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(b ^ 0xFF for b in data[middle : middle + 64])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match=r"is corrupted: its member .* fails its CRC check"):
        load_checkpoint(bad)
    with pytest.raises(ArtifactError, match="corrupted"):
        run_slam(synth_frames, tmp_path / "b", fast_config, resume=bad, progress=False)


def test_a_rerun_into_a_finished_run_is_refused_without_overwrite(
    synth_frames, fast_config, tmp_path
):
    out = tmp_path / "run"
    run_slam(synth_frames, out, fast_config, progress=False, end=3)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(ArtifactError, match=r"holds an earlier run .*--overwrite"):
        run_slam(synth_frames, out, fast_config, progress=False, end=2)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before  # nothing touched
    run_slam(synth_frames, out, fast_config, progress=False, end=2, overwrite=True)
    assert len(load_checkpoint(out / "ckpt.pt")["state"]["poses"]) == 2
