"""Reading trajectories for evaluation: every format, and every bad input the issue names."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nidtools.errors import DatasetError
from nidtools.geometry import pose_from_quat_xyzw
from nidtools.trajectory import read_trajectory, read_tum_trajectory
from tests.helpers.synthetic_trajectories import write_matrix

TUM = "# timestamp tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n3.0 2 0 0 0 0 0 1\n"


def _poses(n=5):
    rng = np.random.default_rng(0)
    return pose_from_quat_xyzw(
        rng.normal(size=(n, 3)), Rotation.random(n, random_state=1).as_quat()
    )


def test_tum_and_matrix_formats_are_detected(tmp_path):
    (tmp_path / "a.txt").write_text(TUM)
    traj, fmt = read_trajectory(tmp_path / "a.txt")
    assert fmt == "tum" and len(traj) == 3 and traj.T_world_cam[2, 0, 3] == 2.0
    T = _poses()
    for rows, name in ((3, "kitti"), (4, "replica")):
        traj, fmt = read_trajectory(write_matrix(tmp_path / f"{name}.txt", T, rows))
        assert fmt == name
        np.testing.assert_allclose(traj.T_world_cam, T, atol=1e-15)
        np.testing.assert_array_equal(traj.timestamps_s, np.arange(5.0))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "holds no poses"),
        ("# only a comment\n\n", "holds no poses"),
        ("1.0 0 0 0 0 0 1\n", r"7 values per line, expected 8 \(TUM"),
        (TUM + "4.0 0 0 0 0 0 0\n", "line 5: 7 columns, expected 8"),
        (TUM + "2.5 0 0 0 0 0 0 1\n", r"timestamps do not increase at pose 3 \(3.000000 then 2.5"),
        (TUM + "4.0 0 0 0 0 0 0 0\n", "pose 4 has a zero quaternion"),
        (TUM + "4.0 0 0 zero 0 0 0 1\n", "not a number"),
        ("nan 0 0 0 0 0 0 1\n", "every pose has NaN or inf values"),
    ],
)
def test_bad_tum_files_are_one_clear_error(tmp_path, text, match):
    path = tmp_path / "est.txt"
    path.write_text(text)
    with pytest.raises(DatasetError, match=match):
        read_trajectory(path, what="estimate")


def test_missing_and_unreadable(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        read_trajectory(tmp_path / "nope.txt")
    with pytest.raises(DatasetError, match="cannot read"):
        read_trajectory(tmp_path)
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(DatasetError, match="cannot read"):
        read_trajectory(tmp_path / "bin.txt")


def test_explicit_format_is_checked(tmp_path):
    path = write_matrix(tmp_path / "m.txt", _poses(), 4)
    with pytest.raises(DatasetError, match="16 columns, expected 12"):
        read_trajectory(path, "kitti")
    with pytest.raises(DatasetError, match="unknown trajectory format 'g2o'"):
        read_trajectory(path, "g2o")


def test_warnings_for_fixable_input(tmp_path, caplog):
    path = tmp_path / "est.txt"
    path.write_text(TUM + "4.0 3 0 0 0 0 0 2\n5.0 nan 0 0 0 0 0 1\n5.0 4 0 0 0 0 0.1 1\n")
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        traj, _ = read_trajectory(path, what="estimate")
    text = caplog.text
    assert "2 of 5 quaternions are not unit length (worst 2.0000); normalised" in text
    assert "dropped 1 of 6 poses with NaN or inf values (the first is pose 5)" in text
    assert len(traj) == 5
    np.testing.assert_allclose(traj.T_world_cam[3, :3, :3], np.eye(3))


def test_repeated_stamps_are_kept_for_evaluation_only(tmp_path, caplog):
    path = tmp_path / "gt.txt"
    path.write_text(TUM + "3.0 2.1 0 0 0 0 0 1\n4.0 2 0 0 0 0 0 1\n")
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        traj, _ = read_trajectory(path, what="ground truth")
    assert len(traj) == 5 and "1 duplicate timestamp(s), the first at poses 3 and 4" in caplog.text
    with pytest.raises(DatasetError, match="do not increase"):
        read_tum_trajectory(path)  # the dataset readers stay strict


def test_bad_matrices(tmp_path, caplog):
    T = _poses()
    T[2, :3, :3] *= 1.01  # off orthonormal: projected back with a warning
    with caplog.at_level(logging.WARNING, logger="nidtools"):
        traj, _ = read_trajectory(write_matrix(tmp_path / "a.txt", T, 3))
    assert "1 of 5 rotation blocks are not orthonormal" in caplog.text
    R = traj.T_world_cam[2, :3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    T[2, :3, 0] *= -1  # a reflection
    with pytest.raises(DatasetError, match="pose 3 has a rotation block with determinant"):
        read_trajectory(write_matrix(tmp_path / "b.txt", T, 3))
    T = _poses()
    with pytest.raises(DatasetError, match=r"bottom row .* must be row-major"):
        read_trajectory(write_matrix(tmp_path / "c.txt", np.swapaxes(T, 1, 2), 4))
