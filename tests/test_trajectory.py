"""TUM trajectory files: the batch writer's text is the one-line formatter's, and reads back."""

import numpy as np
from scipy.spatial.transform import Rotation

from nidtools.trajectory import (
    Trajectory,
    format_tum_line,
    format_tum_lines,
    read_tum_trajectory,
    write_tum_trajectory,
)


def _poses(n: int, dtype=np.float64) -> np.ndarray:
    rng = np.random.default_rng(4)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=5).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T.astype(dtype)


def test_lines_made_at_once_are_the_lines_made_one_by_one():
    t = 1305031102.175304 + np.arange(50) / 30
    for dtype in (np.float64, np.float32):  # float32 on slam's hot path
        T = _poses(50, dtype)
        one_by_one = [format_tum_line(ts, P) for ts, P in zip(t, T, strict=True)]
        assert format_tum_lines(t, T) == one_by_one
    assert format_tum_lines(np.zeros(0), np.zeros((0, 4, 4))) == []


def test_a_written_trajectory_reads_back(tmp_path):
    t = np.arange(20) / 30.0
    T = _poses(20)
    write_tum_trajectory(tmp_path / "t.txt", Trajectory(t, T), header="made here")
    text = (tmp_path / "t.txt").read_text()
    assert text.startswith("# made here\n# timestamp tx ty tz qx qy qz qw\n")
    back = read_tum_trajectory(tmp_path / "t.txt")
    np.testing.assert_allclose(back.timestamps_s, t, atol=1e-6)
    np.testing.assert_allclose(back.T_world_cam, T, atol=1e-6)
