import numpy as np
import pytest

from nidtools.config import resolve_config
from nidtools.datasets import detect_layout, open_sequence
from nidtools.trajectory import read_matrix_trajectory


def test_office0_reads_with_cam_params(replica_office0):
    assert detect_layout(replica_office0) == "replica"
    seq = open_sequence(replica_office0, resolve_config(["replica"]).dataset)
    assert len(seq) == 4
    assert (seq.camera.width, seq.camera.height, seq.camera.fx) == (1200, 680, 600.0)
    assert seq.depth_scale == 6553.5  # from cam_params.json in the parent folder
    poses = read_matrix_trajectory(replica_office0 / "traj.txt")
    assert len(poses) == 2000
    for k, frame in enumerate(seq):
        assert frame.timestamp_s == k
        np.testing.assert_allclose(frame.T_world_cam, poses[k])
        assert frame.color_rgb.shape == (680, 1200, 3)
        valid = frame.depth_m[frame.depth_m > 0]
        assert 0.5 < np.median(valid) < 6.0


def test_missing_depth_image_is_an_error(replica_office0, tmp_path):
    import shutil

    from nidtools.errors import DatasetError

    dst = tmp_path / "office0"
    shutil.copytree(replica_office0, dst)
    (dst / "results" / "depth000002.png").unlink()
    with pytest.raises(DatasetError, match=r"no depth image depth000002\.png"):
        open_sequence(dst)
