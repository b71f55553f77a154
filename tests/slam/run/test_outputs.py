"""What a slam run writes as it goes: ``traj.txt`` in whole rows, whatever the disk does."""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.errors import ArtifactError
from nidtools.slam.run import outputs


def test_a_full_disk_leaves_the_trajectory_in_whole_rows(tmp_path, monkeypatch):
    """A write the disk cuts short is cut back to the last whole row (40 KB free left
    `...0.50` with no newline), and the error names the file."""
    traj = outputs.TrajectoryWriter(tmp_path / "traj.txt", "# header\n")
    traj.write(1.0, np.eye(4))
    real_write = outputs.os.write

    def half(fd, data):
        real_write(fd, data[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs.os, "write", half)
    with pytest.raises(ArtifactError, match=r"cannot write .*traj\.txt: No space left"):
        traj.write(2.0, np.eye(4))
    monkeypatch.undo()
    text = (tmp_path / "traj.txt").read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 2  # the header and row 1
    traj.write(3.0, np.eye(4))  # space again: writing goes on after the whole rows
    traj.close()
    traj.close()  # twice is harmless
    assert [float(r.split()[0]) for r in text.splitlines()[1:]] == [1.0]
    assert len((tmp_path / "traj.txt").read_text().splitlines()) == 3
