"""``nid preprocess`` and ``nid info`` end to end, and every bad input the issue names."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from nidtools.artifacts import FramesReader
from nidtools.datasets import open_sequence
from tests.helpers.cli import assert_one_line_error, run_nid
from tests.helpers.onnx_graphs import single_output_model


def _leftovers(out_dir):
    return sorted(p.name for p in out_dir.iterdir()) if out_dir.exists() else []


def test_preprocess_with_mask_files_and_info(capsys, tiny_tum, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = run_nid(
        capsys,
        "preprocess",
        tiny_tum,
        "-o",
        out,
        "--masks-dir",
        "masks",
        "--set",
        "preprocess.refine.radius_px=3",
    )
    assert code == 0, err
    assert "wrote" in stdout and "6 frames" in stdout
    with FramesReader(out / "frames.h5") as r:
        assert len(r) == 6
        assert r.config_dict["preprocess"]["segmenter"] == "masks"
        assert r.config_dict["preprocess"]["refine"]["radius_px"] == 3
        assert r.config_dict["presets"] == ["tum"]  # chosen from the layout
        f = r[2]
        seq = open_sequence(tiny_tum)
        np.testing.assert_array_equal(f.color_rgb, seq[2].color_rgb)
        mask_png = cv2.imread(str(tiny_tum / "masks" / f"{f.name}.png"), cv2.IMREAD_UNCHANGED) > 0
        np.testing.assert_array_equal(f.mask_raw, mask_png)
        assert f.mask.sum() >= f.mask_raw.sum()
    code, stdout, _ = run_nid(capsys, "info", out / "frames.h5")
    assert code == 0 and "6 at 160x120" in stdout and "segmenter: masks" in stdout
    code, stdout, _ = run_nid(capsys, "info", out / "frames.h5", "--show-config")
    assert code == 0 and "radius_px: 3" in stdout


def test_zero_is_dynamic_convention_and_quiet(capsys, tiny_tum, tmp_path):
    code, stdout, _ = run_nid(
        capsys,
        "preprocess",
        tiny_tum,
        "-o",
        tmp_path / "a",
        "-q",
        "--masks-dir",
        "masks_zero",
        "--set",
        "preprocess.masks.dynamic=zero",
    )
    assert code == 0 and stdout == ""
    run_nid(capsys, "preprocess", tiny_tum, "-o", tmp_path / "b", "-q", "--masks-dir", "masks")
    with (
        FramesReader(tmp_path / "a" / "frames.h5") as a,
        FramesReader(tmp_path / "b" / "frames.h5") as b,
    ):
        np.testing.assert_array_equal(a[0].mask_raw, b[0].mask_raw)


def test_none_segmenter_and_selection(capsys, tiny_tum, tmp_path):
    code, _, err = run_nid(
        capsys,
        "preprocess",
        tiny_tum,
        "-o",
        tmp_path,
        "--segmenter",
        "none",
        "--start",
        "1",
        "--stride",
        "2",
        "-q",
    )
    assert code == 0, err
    with FramesReader(tmp_path / "frames.h5") as r:
        assert len(r) == 3 and not any(f.mask.any() for f in r)


def test_real_model_on_walking_xyz(capsys, fr3_walking_xyz, yolo_model, tmp_path):
    code, stdout, err = run_nid(
        capsys, "preprocess", fr3_walking_xyz, "-o", tmp_path, "--model", yolo_model
    )
    assert code == 0, err
    assert "warning: skipped 1 of 3 colour frames" in err
    # What was chosen and why, before the first frame.
    block = dict(line.split(None, 1) for line in stdout.splitlines()[:6])
    assert list(block) == ["dataset", "camera", "undistort", "config", "segmenter", "output"]
    assert "fx 535.4" in block["camera"]
    assert "groundtruth.txt names rgbd_dataset_freiburg3_walking_xyz.bag" in block["camera"]
    assert block["undistort"].startswith("no: the camera has no distortion")
    assert block["config"].startswith("preset tum, the one for a tum folder")
    assert f"model {yolo_model.resolve()} (from --model)" in block["segmenter"]
    assert "masks person, bicycle" in block["segmenter"]
    assert "19 of 80 classes" in block["segmenter"]
    assert block["output"] == str(tmp_path / "frames.h5")
    # The closing line says which detections were masked and which were not.
    detections = next(ln for ln in stdout.splitlines() if ln.startswith("detections:"))
    assert "(masked)" in detections.split(";")[0] and "person" in detections.split(";")[0]
    with FramesReader(tmp_path / "frames.h5") as r:
        assert len(r) == 2
        assert r.attrs["model_sha256"] and len(r.attrs["model_sha256"]) == 64
        person = r.class_names.index("person")
        for f in r:
            assert (f.detections["class_id"] == person).sum() >= 2
            assert 0.15 < f.mask.mean() < 0.5


# --------------------------------------------------------------------- bad input
def test_missing_directory(capsys, tmp_path):
    code, _, err = run_nid(capsys, "preprocess", tmp_path / "nope", "-o", tmp_path / "out")
    assert_one_line_error(code, err, "does not exist")
    assert _leftovers(tmp_path / "out") == []


def test_unknown_layout(capsys, tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "readme.md").write_text("hi")
    code, _, err = run_nid(capsys, "preprocess", tmp_path / "data", "-o", tmp_path / "out")
    assert_one_line_error(code, err, "unknown dataset layout")


def test_truncated_png_midway_leaves_no_artifact_and_keeps_the_old_one(capsys, tiny_tum, tmp_path):
    out = tmp_path / "out"
    assert run_nid(capsys, "preprocess", tiny_tum, "-o", out, "--segmenter", "none", "-q")[0] == 0
    before = (out / "frames.h5").read_bytes()
    rec = open_sequence(tiny_tum).records[4]
    rec.color_path.write_bytes(rec.color_path.read_bytes()[:300])
    code, _, err = run_nid(capsys, "preprocess", tiny_tum, "-o", out, "--segmenter", "none", "-q")
    assert_one_line_error(code, err, "is a truncated PNG")
    assert (out / "frames.h5").read_bytes() == before
    assert _leftovers(out) == ["frames.h5"]


def test_a_truncated_png_gives_no_libpng_line(capfd, tiny_tum, tmp_path):
    rec = open_sequence(tiny_tum).records[1]
    rec.color_path.write_bytes(rec.color_path.read_bytes()[:300])
    code = subprocess.run(
        [sys.executable, "-m", "nidtools.cli.main", "preprocess", tiny_tum, "-o", tmp_path / "out",
         "--segmenter", "none", "-q"],
        cwd=Path(__file__).resolve().parents[2], capture_output=True, text=True,
    )  # fmt: skip
    assert code.returncode == 1
    assert code.stderr.splitlines() == [
        f"error: colour image {rec.color_path} is a truncated PNG (an interrupted copy?)"
    ]
    assert not (tmp_path / "out").exists()  # a failed run leaves no empty folder


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((60, 80), np.uint16), "is 80x60 but the colour images are 160x120"),
        (np.zeros((120, 160, 3), np.uint8), "expected a single-channel 16-bit PNG"),
        (np.zeros((120, 160), np.uint8), "uint8; expected a single-channel 16-bit PNG"),
    ],
)
def test_bad_depth_images(capsys, tiny_tum, tmp_path, image, match):
    rec = open_sequence(tiny_tum).records[2]
    cv2.imwrite(str(rec.depth_path), image)
    code, _, err = run_nid(
        capsys, "preprocess", tiny_tum, "-o", tmp_path / "out", "--segmenter", "none"
    )
    assert_one_line_error(code, err, match)
    assert not (tmp_path / "out").exists()


def test_wrong_depth_scale(capsys, tiny_tum, tmp_path):
    code, _, err = run_nid(
        capsys,
        "preprocess",
        tiny_tum,
        "-o",
        tmp_path / "out",
        "--segmenter",
        "none",
        "--set",
        "dataset.depth_scale=5",
    )
    assert_one_line_error(code, err, "depth scale looks wrong")


def test_unwritable_output(capsys, tiny_tum, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, _, err = run_nid(
        capsys, "preprocess", tiny_tum, "-o", blocker / "out", "--segmenter", "none"
    )
    assert_one_line_error(code, err, "cannot write to")


def test_model_not_onnx(capsys, tiny_tum, tmp_path):
    junk = tmp_path / "model.onnx"
    junk.write_bytes(b"\x00\x01garbage" * 50)
    code, _, err = run_nid(capsys, "preprocess", tiny_tum, "-o", tmp_path / "out", "--model", junk)
    assert_one_line_error(code, err, "is not an ONNX model")
    assert _leftovers(tmp_path / "out") == []


def test_model_with_wrong_outputs(capsys, tiny_tum, tmp_path):
    model = single_output_model(tmp_path / "relu.onnx")
    code, _, err = run_nid(capsys, "preprocess", tiny_tum, "-o", tmp_path / "out", "--model", model)
    assert_one_line_error(code, err, "not a YOLO segmentation export")


def test_yolo_without_model_and_bad_override(capsys, tiny_tum, tmp_path):
    code, _, err = run_nid(
        capsys, "preprocess", tiny_tum, "-o", tmp_path / "out", "--segmenter", "yolo"
    )
    assert_one_line_error(code, err, "needs a model")
    code, _, err = run_nid(
        capsys, "preprocess", tiny_tum, "-o", tmp_path / "out", "--set", "preprocess.refine.size=3"
    )
    assert_one_line_error(code, err, "unknown config key 'preprocess.refine.size'")


def test_missing_mask_file(capsys, tiny_tum, tmp_path):
    next((tiny_tum / "masks").iterdir()).unlink()
    code, _, err = run_nid(
        capsys, "preprocess", tiny_tum, "-o", tmp_path / "out", "--masks-dir", "masks"
    )
    assert_one_line_error(code, err, "no mask")


def test_info_on_foreign_and_missing_files(capsys, tmp_path):
    code, _, err = run_nid(capsys, "info", tmp_path / "nothing.h5")
    assert_one_line_error(code, err, "does not exist")
    (tmp_path / "x.bin").write_bytes(b"123")
    code, _, err = run_nid(capsys, "info", tmp_path / "x.bin")
    assert_one_line_error(code, err, "not a known nidtools artifact")


def test_the_bare_command_goes_on_without_a_model_and_says_so(capsys, tiny_tum, tmp_path):
    code, _, err = run_nid(capsys, "preprocess", tiny_tum, "-o", tmp_path / "out")
    assert code == 0, err
    warnings = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 1 and "no segmentation model found" in warnings[0]
    assert "nid info --models" in warnings[0]
    with FramesReader(tmp_path / "out" / "frames.h5") as r:
        assert r.attrs["segmenter"] == "none"


def test_a_model_is_found_in_nid_model_then_the_user_folder(
    capsys, tiny_tum, tmp_path, monkeypatch
):
    from nidtools.preprocess.models import find_model, user_model_dir

    assert find_model(None, None) == (None, "")
    folder = user_model_dir()
    folder.mkdir(parents=True)
    (folder / "b.onnx").write_bytes(b"x")
    (folder / "a.onnx").write_bytes(b"x")
    assert find_model(None, None)[0] == folder / "a.onnx"
    assert find_model(None, "cfg.onnx")[0].name == "cfg.onnx"
    monkeypatch.setenv("NID_MODEL", str(tmp_path / "env.onnx"))
    assert find_model(None, "cfg.onnx")[0].name == "env.onnx"
    assert find_model("flag.onnx", "cfg.onnx")[0].name == "flag.onnx"
    code, out, _ = run_nid(capsys, "info", "--models")
    assert code == 0 and "a.onnx" in out and "b.onnx" in out and "env.onnx" in out
