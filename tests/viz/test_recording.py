"""Rerun recordings: `nid slam --record` and `nid view`, read back with rerun's own reader."""

from __future__ import annotations

import builtins
from collections import defaultdict
from pathlib import Path

import pytest

from tests.helpers.cli import assert_one_line_error, run_nid

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

FAST = ["--threads", "1"]


def _entities(path) -> dict[str, set[int]]:
    """Entity path -> frames it was logged at (-1: static)."""
    out: dict[str, set[int]] = defaultdict(set)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.is_static:
            out[chunk.entity_path].add(-1)
        elif "frame" in batch.schema.names:
            out[chunk.entity_path].update(batch.column("frame").to_pylist())
    return out


def test_slam_records_every_frame_and_view_rebuilds_it(capsys, synth_frames, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = run_nid(
        capsys, "slam", synth_frames, "-o", out, "--end", "8", "--save-masks",
        "--record", out / "slam.rrd", "--set", "viz.map_every=4", *FAST,
    )  # fmt: skip
    assert code == 0, err
    wrote = stdout.strip().splitlines()[-1]  # the closing line names every file written
    assert wrote.startswith("wrote ") and {"slam.rrd", "masks.h5", "traj.txt"} <= {
        Path(p).name for p in wrote.removeprefix("wrote ").split(", ")
    }
    live_bytes = (out / "slam.rrd").read_bytes()
    live = _entities(out / "slam.rrd")
    frames = set(range(8))
    for name in ("rgb", "depth", "mask"):
        assert live[f"/world/slam/camera/image/{name}"] - {-1} == frames, name
    assert live["/world/slam/camera"] == frames  # the pose, per frame
    assert live["/world/slam/path"] == frames
    assert live["/world/slam/camera/image"] == {-1}  # the pinhole
    assert {3, 7} <= live["/world/slam/map"]  # every 4th frame, and at the end
    assert 0 in live["/world/slam/keyframes"]
    assert not list(out.glob(".*.tmp"))  # written under a temporary name, renamed

    code, _, err = run_nid(capsys, "extract-mesh", out / "ckpt.pt", "-o", out / "mesh.ply", "-q")
    assert code == 0, err
    code, stdout, err = run_nid(capsys, "view", out, "--set", "viz.map_every=4")
    assert code == 0, err
    assert "8 frames" in stdout and "masks.h5" in stdout and "mesh.ply" in stdout
    assert (out / "slam.rrd").read_bytes() == live_bytes  # the live recording is kept
    after = _entities(out / "view.rrd")
    for name in ("rgb", "depth", "mask"):
        assert after[f"/world/slam/camera/image/{name}"] - {-1} == frames, name
    assert after["/world/mesh"] == {-1}
    assert after["/world/slam/camera"] == frames


def test_view_of_a_folder_without_a_run_is_one_line(capsys, tmp_path):
    code, _, err = run_nid(capsys, "view", tmp_path)
    assert_one_line_error(code, err, "no frames.h5")


def test_without_rerun_the_flag_says_what_to_install(capsys, synth_frames, tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_rerun(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    out = tmp_path / "run"
    code, _, err = run_nid(capsys, "slam", synth_frames, "-o", out, "--record", out / "x.rrd")
    assert_one_line_error(code, err, "pip install 'nidtools[viz]'")
    assert not out.exists()  # refused before any work


def test_view_with_an_unreadable_mesh_is_one_line_and_leaves_no_file(
    capsys, synth_frames, tmp_path
):
    from nidtools.artifacts.frames import FramesReader
    from nidtools.trajectory import format_tum_line

    run = tmp_path / "run"
    run.mkdir()
    with FramesReader(synth_frames) as reader:
        lines = [format_tum_line(f.timestamp_s, f.T_world_cam) for f in reader]
    (run / "traj.txt").write_text("\n".join(lines) + "\n")
    (run / "mesh.ply").write_bytes(b"ply\nformat nonsense\n")
    code, _, err = run_nid(capsys, "view", run, "--frames-file", synth_frames, "-q")
    assert_one_line_error(code, err, "cannot read mesh")
    assert not (run / "view.rrd").exists() and not list(run.glob(".*.tmp"))


def test_view_finds_the_frames_of_a_moved_run_through_its_checkpoint(
    capsys, synth_frames, tmp_path, monkeypatch
):
    """The checkpoint names its frames file relative to itself: a project folder moved
    elsewhere, opened from a third folder, still finds them."""
    import shutil

    project = tmp_path / "project"
    (project / "data").mkdir(parents=True)
    shutil.copy(synth_frames, project / "data" / "frames.h5")
    code, _, err = run_nid(
        capsys, "slam", project / "data" / "frames.h5", "-o", project / "out", "--end", "3",
        "-q", *FAST,
    )  # fmt: skip
    assert code == 0, err
    shutil.move(project, tmp_path / "moved")
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    code, stdout, err = run_nid(capsys, "view", "../moved/out")
    assert code == 0, err
    assert "../moved/out/../data/frames.h5" in stdout or "moved/data/frames.h5" in stdout
    assert (tmp_path / "moved" / "out" / "view.rrd").is_file()
