import logging
import shutil

import numpy as np
import pytest

from nidtools.config import DatasetConfig, resolve_config
from nidtools.datasets import detect_layout, open_sequence
from nidtools.errors import DatasetError
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.tiny_sequence import FX, render_frame


def test_fr1_rpy_associates_all_200_frames(fr1_rpy):
    seq = open_sequence(fr1_rpy, resolve_config(["tum"]).dataset)
    assert len(seq) == 200
    assert seq.layout == "tum"
    # fr1 intrinsics from the folder name; the frames are undistorted with the same K.
    assert (seq.raw_camera.fx, seq.raw_camera.cy) == (517.3, 255.3)
    assert seq.raw_camera.is_distorted and not seq.camera.is_distorted
    frame = seq[0]
    assert frame.color_rgb.shape == (480, 640, 3) and frame.color_rgb.dtype == np.uint8
    assert frame.depth_m.dtype == np.float32
    assert 0.3 < np.median(frame.depth_m[frame.depth_m > 0]) < 5
    # Every frame lies inside the 100 Hz ground truth.
    assert all(r.T_world_cam is not None for r in seq.records)


def test_fr1_ground_truth_is_interpolated_at_frame_times(fr1_rpy):
    seq = open_sequence(fr1_rpy)
    gt = read_tum_trajectory(fr1_rpy / "groundtruth.txt")
    rec = seq.records[10]
    k = np.searchsorted(gt.timestamps_s, rec.timestamp_s)
    t0, t1 = gt.timestamps_s[k - 1], gt.timestamps_s[k]
    a = (rec.timestamp_s - t0) / (t1 - t0)
    expected = (1 - a) * gt.T_world_cam[k - 1, :3, 3] + a * gt.T_world_cam[k, :3, 3]
    np.testing.assert_allclose(rec.T_world_cam[:3, 3], expected, atol=1e-9)


def test_fr1_distortion_can_be_ignored(fr1_rpy):
    seq = open_sequence(fr1_rpy, DatasetConfig(undistort=False, end=1))
    assert seq.undistorter is None and seq.camera.is_distorted
    raw = seq[0].color_rgb
    und = open_sequence(fr1_rpy, DatasetConfig(end=1))[0].color_rgb
    assert np.abs(raw.astype(int) - und.astype(int)).mean() > 5  # undistortion moves pixels


def test_walking_xyz_skips_the_frame_without_depth(fr3_walking_xyz, caplog):
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        seq = open_sequence(fr3_walking_xyz)
    assert len(seq) == 2
    assert seq.skipped_no_depth == 1
    assert [r.name for r in seq.records] == ["1341846313.592026", "1341846316.570121"]
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "skipped 1 of 3 colour frames" in warnings[0].getMessage()
    assert seq.camera.fx == 535.4 and not seq.camera.is_distorted  # fr3
    # The first frame precedes the ground truth's start; the second is inside it.
    assert seq.records[0].T_world_cam is None and seq.records[1].T_world_cam is not None


def test_sequence_without_depth_is_refused(fr3_halfsphere):
    with pytest.raises(DatasetError, match="no depth"):
        open_sequence(fr3_halfsphere)


def test_start_end_stride(tiny_tum):
    seq = open_sequence(tiny_tum, DatasetConfig(start=1, end=5, stride=2))
    assert [f.index for f in seq] == [0, 1]
    full = open_sequence(tiny_tum)
    assert seq.timestamps_s.tolist() == full.timestamps_s[1:5:2].tolist()
    with pytest.raises(DatasetError, match="no frames selected"):
        open_sequence(tiny_tum, DatasetConfig(start=10))
    with pytest.raises(DatasetError, match="stride"):
        open_sequence(tiny_tum, DatasetConfig(stride=0))


def test_tiny_sequence_depth_is_exact_and_intrinsics_come_from_yaml(tiny_tum):
    seq = open_sequence(tiny_tum)
    assert seq.camera.fx == FX
    frame = seq[0]
    _, depth, _ = render_frame(160, 120, 0.0, 0.3)
    np.testing.assert_allclose(frame.depth_m, depth, atol=1e-4)  # 1/5000 m quantisation
    np.testing.assert_allclose(frame.T_world_cam, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(seq[3].T_world_cam[:3, 3], [0.06, 0, 0], atol=1e-6)


def test_missing_depth_frames_skipped_with_one_warning(tmp_path, caplog):
    from tests.helpers.tiny_sequence import make_tiny_tum

    root = make_tiny_tum(tmp_path / "s", drop_depth=(1, 4))
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        seq = open_sequence(root)
    assert len(seq) == 4
    msgs = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert msgs == ["skipped 2 of 6 colour frames with no depth frame within 0.02 s"]


def test_unknown_layout_and_missing_folder(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        detect_layout(tmp_path / "nope")
    (tmp_path / "junk.txt").write_text("x")
    with pytest.raises(DatasetError, match="unknown dataset layout"):
        detect_layout(tmp_path)


def test_camera_not_deducible(tiny_tum):
    (tiny_tum / "intrinsics.yaml").unlink()
    with pytest.raises(DatasetError, match="cannot tell the camera"):
        open_sequence(tiny_tum)
    assert open_sequence(tiny_tum, DatasetConfig(camera="freiburg3")).camera.fx == 535.4


def _first_depth(root):
    return root / open_sequence(root).records[0].depth_path.relative_to(root)


def test_truncated_png_is_a_clear_error(tiny_tum):
    path = _first_depth(tiny_tum)
    path.write_bytes(path.read_bytes()[:200])
    seq = open_sequence(tiny_tum)
    with pytest.raises(DatasetError, match="is a truncated PNG"):
        seq[0]


def test_depth_of_wrong_size_or_type(tiny_tum):
    import cv2

    path = _first_depth(tiny_tum)
    cv2.imwrite(str(path), np.zeros((60, 80), np.uint16))
    with pytest.raises(DatasetError, match="is 80x60 but the colour images are 160x120"):
        open_sequence(tiny_tum)[0]
    cv2.imwrite(str(path), np.zeros((120, 160, 3), np.uint8))
    with pytest.raises(DatasetError, match="3-channel uint8; expected a single-channel 16-bit PNG"):
        open_sequence(tiny_tum)[0]


def test_colour_of_wrong_size(tiny_tum):
    import cv2

    rec = open_sequence(tiny_tum).records[0]
    cv2.imwrite(str(rec.color_path), np.zeros((100, 100, 3), np.uint8))
    match = r"is 100x100 but the camera is 160x120 \(.*intrinsics.yaml\)"
    with pytest.raises(DatasetError, match=match):
        open_sequence(tiny_tum)[0]


def test_wrong_depth_scale_is_refused(tiny_tum):
    seq = open_sequence(tiny_tum, DatasetConfig(depth_scale=1.0))  # metres read as units
    with pytest.raises(DatasetError, match="depth scale looks wrong"):
        seq.check_depth_scale()
    open_sequence(tiny_tum).check_depth_scale()


def test_malformed_lists(tiny_tum):
    (tiny_tum / "rgb.txt").write_text("abc rgb/x.png\n")
    with pytest.raises(DatasetError, match="not a timestamp"):
        open_sequence(tiny_tum)


def test_copy_of_real_folder_keeps_working(fr1_xyz, tmp_path):
    # A copy elsewhere keeps its layout and camera (named by the folder).
    dst = tmp_path / "rgbd_dataset_freiburg1_xyz_copy"
    shutil.copytree(fr1_xyz, dst)
    seq = open_sequence(dst)
    # 9 of 10: depth runs ~15 ms ahead of colour here, and the one-to-one greedy
    # matching of TUM's associate.py shifts one pair along and drops the last frame.
    assert len(seq) == 9 and seq.raw_camera.fx == 517.3


def test_ground_truth_with_a_repeated_timestamp(tiny_tum, caplog):
    # The official fr3/walking_static ground truth repeats a stamp; the reader copes.
    gt = tiny_tum / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    gt.write_text("\n".join([*lines[:5], lines[4], *lines[5:]]) + "\n")
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        seq = open_sequence(tiny_tum)
    assert all(r.T_world_cam is not None for r in seq.records)
    assert any("duplicate timestamp" in r.getMessage() for r in caplog.records)


def test_rows_out_of_order_are_read_sorted_and_a_row_twice_once(tiny_tum, caplog):
    expected = open_sequence(tiny_tum).timestamps_s
    lines = (tiny_tum / "rgb.txt").read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if ln and not ln.startswith("#")]
    (tiny_tum / "rgb.txt").write_text("\n".join([*header, *rows[::-1], rows[2]]) + "\n")
    with caplog.at_level(logging.WARNING):
        seq = open_sequence(tiny_tum)
    np.testing.assert_array_equal(seq.timestamps_s, expected)
    assert seq.skipped_no_depth == 0  # the row listed twice is no frame without depth
    assert "out of time order" in caplog.text and "lists 1 rows twice" in caplog.text


def test_one_timestamp_for_two_files_is_refused(tiny_tum):
    rows = (tiny_tum / "rgb.txt").read_text().splitlines()
    stamp = next(ln for ln in rows if ln and not ln.startswith("#")).split()[0]
    (tiny_tum / "rgb.txt").write_text("\n".join([*rows, f"{stamp} rgb/other.png"]) + "\n")
    with pytest.raises(DatasetError, match=f"lists timestamp {stamp} for two different files"):
        open_sequence(tiny_tum)


def test_frames_without_ground_truth_are_counted_by_cause(tiny_tum):
    gt = (tiny_tum / "groundtruth.txt").read_text().splitlines()
    rows = [ln for ln in gt if ln and not ln.startswith("#")]
    # Keep the first two and the last samples: frames 0-1 keep their pose, the frames
    # between them and the last lie in a gap, and the last frame lies past the end.
    (tiny_tum / "groundtruth.txt").write_text("\n".join([*rows[:2], *rows[-3:-2]]) + "\n")
    seq = open_sequence(tiny_tum, DatasetConfig(gt_tolerance_s=0.05))
    outside, in_gaps = seq.ground_truth_gaps()
    have = sum(r.T_world_cam is not None for r in seq._records)
    assert have + outside + in_gaps == len(seq) and in_gaps > 0


def test_the_bag_named_in_the_lists_beats_a_misleading_folder_name(fr1_xyz, tmp_path, caplog):
    # fr1 frames in a folder named like an fr3 sequence: before, they were read with fr3
    # intrinsics and no undistortion (ATE 1.75 -> 2.00 cm), with nothing said.
    dst = tmp_path / "fr3_walking_xyz"
    shutil.copytree(fr1_xyz, dst)
    with caplog.at_level(logging.WARNING):
        seq = open_sequence(dst)
    assert seq.raw_camera.fx == 517.3 and seq.undistorter is not None
    assert "rgb.txt names rgbd_dataset_freiburg1_xyz.bag" in seq.camera_source
    assert "'fr3_walking_xyz' says freiburg3" in caplog.text and "using freiburg1" in caplog.text
    # Without the header the folder's name is all there is, and the source says so.
    for name in ("rgb.txt", "depth.txt", "groundtruth.txt"):
        path = dst / name
        lines = path.read_text().splitlines(True)
        path.write_text("".join(ln for ln in lines if "file:" not in ln))
    seq = open_sequence(dst)
    assert seq.raw_camera.fx == 535.4
    assert seq.camera_source == "preset freiburg3: the folder name 'fr3_walking_xyz'"
    # A camera set in the config wins over both, and says it came from there.
    seq = open_sequence(dst, DatasetConfig(camera="freiburg1"))
    assert seq.raw_camera.fx == 517.3 and seq.camera_source == "dataset.camera: freiburg1"


def test_camera_source_of_a_yaml_and_of_the_bonn_name(tiny_tum, bonn_crowd):
    assert open_sequence(tiny_tum).camera_source == str(tiny_tum / "intrinsics.yaml")
    assert open_sequence(bonn_crowd).camera_source.startswith("preset bonn: the folder name")
