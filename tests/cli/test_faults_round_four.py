"""Issue 47's faults, each ending in one ``error:`` line, at once: configs that are too
deep, too long or not UTF-8, FIFOs where files are read, and frames edited after they
were written."""

from __future__ import annotations

import os
import time

import h5py
import numpy as np
import pytest

from nidtools.artifacts import FramesReader
from nidtools.config import config_from_yaml, resolve_config
from nidtools.errors import ArtifactError, ConfigError
from tests.helpers.cli import assert_one_line_error, run_nid
from tests.helpers.slam_frames import FAST

SETS = [arg for item in FAST for arg in ("--set", item)]


# ------------------------------------------------------------------ configs
def test_a_200k_deep_yaml_list_is_one_line(capsys, tmp_path):
    deep = tmp_path / "deep.yaml"
    deep.write_text("slam:\n  x: " + "[" * 200_000 + "]" * 200_000 + "\n")
    code, _, err = run_nid(capsys, "slam", tmp_path / "none.h5", "--config", deep)
    assert_one_line_error(code, err, "nests more than 64 levels deep")
    code, _, err = run_nid(capsys, "slam", tmp_path / "none.h5", "--set", "slam.x=" + "[" * 200_000)
    assert_one_line_error(code, err, "override")


def test_a_5000_digit_integer_and_a_latin1_file_are_one_line(capsys, tmp_path):
    with pytest.raises(ConfigError, match="integer of more than 4300 digits"):
        resolve_config(overrides=["mesh.voxel_m=" + "9" * 5000])
    code, _, err = run_nid(capsys, "slam", tmp_path / "none.h5", "--set", "a.b=" + "9" * 5000)
    assert_one_line_error(code, err, "integer of more than 4300 digits")
    latin1 = tmp_path / "latin1.yaml"
    latin1.write_bytes("mesh:\n  voxel_m: 0.05  # caf\xe9\n".encode("latin-1"))
    code, _, err = run_nid(capsys, "slam", tmp_path / "none.h5", "--config", latin1)
    assert_one_line_error(code, err, "is not UTF-8 text (byte 0xe9 at offset 28)")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)))
    code, _, err = run_nid(capsys, "slam", tmp_path / "none.h5", "--config", binary)
    assert_one_line_error(code, err, "is not UTF-8 text")


def test_a_huge_value_is_cut_in_the_error_line(capsys, tmp_path):
    huge = tmp_path / "huge.yaml"
    huge.write_text("preprocess:\n  segmenter: " + "a" * 10_000_000 + "\n")
    code, _, err = run_nid(capsys, "preprocess", tmp_path, "--config", huge)
    assert_one_line_error(code, err, "characters cut")
    assert len(err) < 1200


@pytest.mark.parametrize(
    "stored, match",
    [
        ("- a\n- b\n", "is a list, not a mapping"),
        ("!!python/object:os.system {}\n", "is not valid YAML"),
        ("schema_version: [1]\n", "is not a number"),
    ],
)
def test_a_stored_config_that_is_not_a_config_is_one_error(stored, match):
    with pytest.raises(ConfigError, match=match):
        config_from_yaml(stored)


# ------------------------------------------------------------------ FIFOs
def _fifo(path):
    os.mkfifo(path)
    return path


def test_evaluate_refuses_a_fifo_at_once(capsys, tmp_path, fr1_xyz):
    fifo = _fifo(tmp_path / "traj.fifo")
    gt = fr1_xyz / "groundtruth.txt"
    for args in ((fifo, "--gt", gt), (gt, "--gt", fifo), (gt, "--gt", gt, "--mesh", fifo)):
        t0 = time.perf_counter()
        code, _, err = run_nid(capsys, "evaluate", *args)
        assert time.perf_counter() - t0 < 5
        assert_one_line_error(code, err, f"{fifo} is a FIFO (named pipe), not a regular file")


def test_readers_refuse_a_fifo_found_in_a_run_folder(tmp_path):
    from nidtools.artifacts.slam_log import read_records
    from nidtools.slam.run.checkpoint import load_checkpoint
    from nidtools.trajectory import read_tum_trajectory

    fifo = _fifo(tmp_path / "log.jsonl")
    for read in (read_records, load_checkpoint, FramesReader):
        with pytest.raises(ArtifactError, match="is a FIFO"):
            read(fifo)
    with pytest.raises(Exception, match="is a FIFO"):
        read_tum_trajectory(fifo)


def test_resume_with_the_log_replaced_by_a_fifo_is_refused(capsys, synth_frames, tmp_path):
    out = tmp_path / "run"
    code, _, err = run_nid(capsys, "slam", synth_frames, "-o", out, "--end", "4", *SETS, "-q")
    assert code == 0, err
    (out / "log.jsonl").unlink()
    _fifo(out / "log.jsonl")
    t0 = time.perf_counter()
    code, _, err = run_nid(capsys, "slam", "--resume", out / "ckpt.pt", "--end", "6", "-q")
    assert time.perf_counter() - t0 < 30
    assert_one_line_error(code, err, "log.jsonl is a FIFO (named pipe), not a regular file")


# ------------------------------------------------------------------ frames edited
def _edited_copy(src, dst, edit):
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "a") as h5:
        edit(h5)
    return dst


def test_frames_edited_after_writing_are_refused(capsys, synth_frames, tmp_path):
    def flip_colour(h5):
        stored = h5["color"][3]
        stored.reshape(-1)[:200] ^= 0xFF  # 200 flipped bytes, a valid chunk again
        h5["color"][3] = stored

    with FramesReader(synth_frames) as reader:
        depth_m = np.stack([reader.read_field("depth", i) for i in range(len(reader))])

    def nan_depth(h5):
        del h5["depth"]  # float32 metres can hold a NaN; sensor units cannot
        h5.create_dataset("depth", data=depth_m, chunks=(1, *depth_m.shape[1:]))
        h5["depth"][3] = np.nan

    for name, edit in (("colour", flip_colour), ("depth", nan_depth)):
        edited = _edited_copy(synth_frames, tmp_path / f"{name}.h5", edit)
        with FramesReader(edited) as reader:
            with pytest.raises(ArtifactError, match=r"frame 3 of .* is not what was written"):
                reader.read(3, raw=False)
        code, _, err = run_nid(capsys, "slam", edited, "-o", tmp_path / name, *SETS, "-q")
        assert_one_line_error(code, err, "frame 3 of")
        assert "content hash differs" in err


# ------------------------------------------------------------------ a foreign checkpoint
def test_a_checkpoint_copied_in_from_another_run_is_refused(capsys, synth_frames, tmp_path):
    from tests.helpers.slam_frames import make_frames

    other_frames = make_frames(tmp_path / "other_seq", seed=7)
    run, other = tmp_path / "run", tmp_path / "other"
    for frames, out in ((synth_frames, run), (other_frames, other)):
        code, _, err = run_nid(capsys, "slam", frames, "-o", out, "--end", "5", *SETS, "-q")
        assert code == 0, err
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    (run / "ckpt.pt").write_bytes((other / "ckpt.pt").read_bytes())  # cp other/ckpt.pt run/
    before["ckpt.pt"] = (run / "ckpt.pt").read_bytes()
    code, _, err = run_nid(capsys, "slam", "--resume", run / "ckpt.pt", "--end", "8", "-q")
    assert_one_line_error(code, err, "is of another sequence")
    assert "is not the checkpoint of the run in" in err
    after = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    assert after == before  # the old run intact


# ------------------------------------------------------------------ small ones
def test_slam_of_frames_with_no_valid_depth_is_an_error_not_an_empty_result(
    capsys, tiny_tum, tmp_path
):
    import cv2

    for png in (tiny_tum / "depth").glob("*.png"):
        cv2.imwrite(str(png), np.zeros((120, 160), np.uint16))
    code, _, err = run_nid(
        capsys, "preprocess", tiny_tum, "-o", tmp_path / "pre", "--segmenter", "none", "-q"
    )
    assert code == 0, err  # preprocess stores it: no depth is not a malformed file
    code, _, err = run_nid(capsys, "slam", tmp_path / "pre" / "frames.h5", *SETS, "-q")
    assert_one_line_error(code, err, "could be tracked (skipped: no valid static depth: 6)")


@pytest.mark.parametrize("stamp", [np.nan, 1e300])
def test_frames_with_a_timestamp_that_is_not_a_time_are_refused(
    capsys, synth_frames, tmp_path, stamp
):
    edited = tmp_path / "frames.h5"
    edited.write_bytes(synth_frames.read_bytes())
    with h5py.File(edited, "a") as h5:
        h5["timestamp_s"][5] = stamp  # 1e300 comes before frame 6's time
    code, _, err = run_nid(capsys, "slam", edited, "-o", tmp_path / "run", *SETS, "-q")
    assert_one_line_error(code, err, "timestamp")
    assert "frame 5's timestamp is nan" in err or "frame 6's timestamp" in err


def test_intrinsics_with_a_nan_focal_length_are_refused_by_preprocess(capsys, tiny_tum, tmp_path):
    yaml_path = tiny_tum / "intrinsics.yaml"
    text = yaml_path.read_text()
    yaml_path.write_text("\n".join(
        "fx: .nan" if line.startswith("fx:") else line for line in text.splitlines()
    ) + "\n")  # fmt: skip
    code, _, err = run_nid(capsys, "preprocess", tiny_tum, "-o", tmp_path / "pre", "-q")
    assert_one_line_error(code, err, "fx nan is not a positive number")
    assert not (tmp_path / "pre" / "frames.h5").exists()


# ------------------------------------------------------------------ malformed checkpoints
@pytest.fixture(scope="module")
def small_run(tmp_path_factory, synth_frames):
    out = tmp_path_factory.mktemp("ckpt_run") / "run"
    from nidtools.cli.main import main

    try:
        main(["slam", str(synth_frames), "-o", str(out), "--end", "5", *SETS, "-q"])
    except SystemExit as exc:
        assert exc.code in (0, None)
    return out


def _resaved(src, dst, edit):
    import torch

    payload = torch.load(src, map_location="cpu", weights_only=True)
    edit(payload)
    torch.save(payload, dst)
    return dst


def _first_map_tensor(payload):
    state = payload["state"]["map"]
    key = next(k for k, v in state.items() if hasattr(v, "shape") and v.ndim >= 2)
    return state, key


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda p: p.update(config_yaml=["a", "b"]), "its config is not a YAML text"),
        (lambda p: p.update(config_yaml="!!python/object:os.system {}\n"), "not valid YAML"),
        (lambda p: p.pop("state"), "it holds no run state"),
        (lambda p: p.update(T_out_world=p["T_out_world"][:3, :3]), "not a finite 4x4 matrix"),
        (lambda p: p["camera"].update(fx=float("nan")), "fx nan is not a positive number"),
    ],
)
def test_a_checkpoint_with_malformed_parts_is_one_line_everywhere(
    capsys, small_run, tmp_path, edit, match
):
    ckpt = _resaved(small_run / "ckpt.pt", tmp_path / "ckpt.pt", edit)
    for args in (("info", ckpt), ("extract-mesh", ckpt, "-o", tmp_path / "m.ply")):
        code, _, err = run_nid(capsys, *args)
        assert_one_line_error(code, err, match)


def test_a_checkpoint_whose_map_has_another_shape_is_one_line(capsys, small_run, tmp_path):
    def shrink(payload):
        state, key = _first_map_tensor(payload)
        state[key] = state[key][..., :1].clone()

    ckpt = _resaved(small_run / "ckpt.pt", tmp_path / "ckpt.pt", shrink)
    code, _, err = run_nid(capsys, "extract-mesh", ckpt, "-o", tmp_path / "m.ply")
    assert_one_line_error(code, err, "its map does not fit its own config")
