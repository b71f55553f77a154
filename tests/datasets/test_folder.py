import cv2
import numpy as np
import pytest

from nidtools.datasets import detect_layout, open_sequence
from nidtools.errors import DatasetError


def _make_folder(root, n=4, poses=True):
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(n):
        cv2.imwrite(str(root / "rgb" / f"{i:04d}.jpg"), np.full((48, 64, 3), 40 * i, np.uint8))
        cv2.imwrite(str(root / "depth" / f"{i:04d}.png"), np.full((48, 64), 1000 + i, np.uint16))
    (root / "intrinsics.yaml").write_text(
        "fx: 50\nfy: 50\ncx: 31.5\ncy: 23.5\nwidth: 64\nheight: 48\ndepth_scale: 1000\nfps: 10\n"
    )
    if poses:
        (root / "poses.txt").write_text(
            "".join(f"{i:.3f} {i * 0.1:.3f} 0 0 0 0 0 1\n" for i in range(n))
        )
    return root


def test_folder_layout(tmp_path):
    root = _make_folder(tmp_path / "cam")
    assert detect_layout(root) == "folder"
    seq = open_sequence(root)
    assert len(seq) == 4
    f = seq[2]
    assert f.timestamp_s == pytest.approx(2.0)  # numeric stems are timestamps
    assert f.depth_m[0, 0] == pytest.approx(1.002)
    np.testing.assert_allclose(f.T_world_cam[:3, 3], [0.2, 0, 0], atol=1e-9)


def test_folder_timestamps_file_and_missing_depth(tmp_path):
    root = _make_folder(tmp_path / "cam", poses=False)
    (root / "depth" / "0001.png").unlink()
    (root / "timestamps.txt").write_text("5.0\n5.1\n5.2\n5.3\n")
    seq = open_sequence(root)
    assert seq.timestamps_s.tolist() == [5.0, 5.2, 5.3]
    assert seq.skipped_no_depth == 1
    assert seq[0].T_world_cam is None


def test_folder_without_depth_scale(tmp_path):
    root = _make_folder(tmp_path / "cam")
    (root / "intrinsics.yaml").write_text(
        "fx: 50\nfy: 50\ncx: 31.5\ncy: 23.5\nwidth: 64\nheight: 48\n"
    )
    with pytest.raises(DatasetError, match="no depth_scale"):
        open_sequence(root)
