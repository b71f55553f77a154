"""Atomic writes: the file appears only on commit, with the mode a plain open() gives."""

from __future__ import annotations

import os
import stat

import pytest

from nidtools.artifacts.base import AtomicFile, atomic_output, current_umask


@pytest.fixture
def umask():
    """Set a umask for one test and restore the old one."""
    old = os.umask(0o022)
    os.umask(old)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_current_umask_reads_the_process_umask(umask):
    umask(0o027)
    assert current_umask() == 0o027
    umask(0o002)
    assert current_umask() == 0o002


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_a_committed_file_honours_the_umask_like_open(tmp_path, umask, mask, expected):
    umask(mask)
    with atomic_output(tmp_path / "out.txt") as tmp:
        tmp.write_text("x")
        assert not (tmp_path / "out.txt").exists()
    assert _mode(tmp_path / "out.txt") == expected
    with open(tmp_path / "plain.txt", "w") as f:  # what the user expects
        f.write("x")
    assert _mode(tmp_path / "plain.txt") == expected


def test_a_discarded_file_leaves_nothing_and_keeps_the_old_one(tmp_path):
    (tmp_path / "out.txt").write_text("old")
    atomic = AtomicFile(tmp_path / "out.txt")
    atomic.tmp_path.write_text("new")
    atomic.discard()
    assert (tmp_path / "out.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
