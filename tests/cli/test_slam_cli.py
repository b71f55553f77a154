"""``nid slam`` and ``nid extract-mesh`` from the command line."""

import pytest

from nidtools.config import config_from_yaml
from nidtools.slam.run.checkpoint import load_checkpoint
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.cli import assert_one_line_error, run_nid
from tests.helpers.slam_frames import FAST

pytestmark = pytest.mark.slow


def _sets():
    out = []
    for item in FAST:
        out += ["--set", item]
    return out


def test_slam_then_extract_mesh(capsys, synth_frames, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = run_nid(
        capsys, "slam", synth_frames, "-o", out, "--end", "6", "--threads", "1", *_sets()
    )
    assert code == 0, err
    assert "tracked 6 of 16 frames" in stdout and "s per frame" in stdout
    assert len(read_tum_trajectory(out / "traj.txt")) == 6
    # --threads is the config's slam.threads, stored with the run.
    stored = config_from_yaml(load_checkpoint(out / "ckpt.pt")["config_yaml"])
    assert stored.slam.threads == 1
    # Without --config, slam applies the shipped presets preprocess used (tum here; bonn
    # would pick the hybrid front-end).
    assert stored.presets == ["tum"]
    # Resume takes the checkpoint's config without it being given again.
    code, stdout, err = run_nid(
        capsys, "slam", synth_frames, "-o", out, "--resume", out / "ckpt.pt", "--end", "8"
    )
    assert code == 0, err
    assert "resumed at frame 6" in stdout
    assert len(read_tum_trajectory(out / "traj.txt")) == 8
    # --end is one past the last frame, as in preprocess: not past the checkpoint is refused.
    code, _, err = run_nid(
        capsys, "slam", synth_frames, "-o", out, "--resume", out / "ckpt.pt", "--end", "8"
    )
    assert code == 1 and err.startswith("error: --end 8 is not past frame 8")
    assert len(read_tum_trajectory(out / "traj.txt")) == 8
    code, stdout, err = run_nid(
        capsys, "extract-mesh", out / "ckpt.pt", "-o", out / "mesh.obj", "--voxel", "0.04",
        "--threads", "1",
    )  # fmt: skip
    assert code == 0, err
    assert (out / "mesh.obj").stat().st_size > 1000 and "faces" in stdout
    code, stdout, _ = run_nid(capsys, "info", out / "mesh.obj")
    assert code == 0 and "vertices" in stdout
    # nid info reads the slam log and the evaluate report too.
    code, stdout, err = run_nid(capsys, "info", out / "log.jsonl")
    assert code == 0, err
    assert "nid slam log, frames 0-7 (8 records" in stdout and "resumed at frame 6" in stdout
    assert "s per frame" in stdout and "motion masks only" in stdout
    assert "memory: peak" in stdout  # from the log's closing run record
    gt = synth_frames.parent.parent / "seq" / "groundtruth.txt"
    assert run_nid(capsys, "evaluate", out / "traj.txt", "--gt", gt, "-o", out / "m.json")[0] == 0
    code, stdout, err = run_nid(capsys, "info", out / "m.json")
    assert code == 0 and "8 poses matched, ATE" in stdout, err
    code, stdout, _ = run_nid(capsys, "info", out / "m.json", "--show-config")
    assert code == 0 and "evaluate:" in stdout


def test_bad_input_is_one_line(capsys, synth_frames, tmp_path):
    code, _, err = run_nid(capsys, "slam", tmp_path / "missing.h5", "-o", tmp_path / "o")
    assert_one_line_error(code, err, "does not exist")
    code, _, err = run_nid(
        capsys, "slam", synth_frames, "-o", tmp_path / "o", "--resume", tmp_path / "missing.pt"
    )
    assert_one_line_error(code, err, "does not exist")
    code, _, err = run_nid(
        capsys, "extract-mesh", tmp_path / "missing.pt", "-o", tmp_path / "m.ply"
    )
    assert_one_line_error(code, err, "does not exist")
    code, _, err = run_nid(capsys, "extract-mesh", synth_frames, "-o", tmp_path / "m.stl")
    assert_one_line_error(code, err, "extension")


def test_threads_must_not_be_negative(capsys, synth_frames, tmp_path):
    for command in (["slam", synth_frames], ["extract-mesh", tmp_path / "c.pt"]):
        code, _, err = run_nid(capsys, *command, "-o", tmp_path / "o.ply", "--threads", "-1")
        assert_one_line_error(code, err, "--threads")


@pytest.mark.parametrize(
    ("args", "server"),
    [(["--set", "slam.threads=1"], False), (["--threads", "1"], False), (["--threads", "2"], True)],
)
def test_the_mapping_process_server_starts_only_where_a_mapping_process_follows(
    synth_frames, tmp_path, args, server
):
    # The server imports torch in the background: beside a one-thread job, that import
    # only took the core of the job beside it (two such jobs at once: 1.02x -> 1.40x).
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys\n"
        "from multiprocessing import forkserver\n"
        "from cli.main import main\n"
        "try:\n"
        "    main(sys.argv[1:])\n"
        "finally:\n"
        "    print(forkserver._forkserver._forkserver_pid is not None)\n"
    )
    argv = ["slam", str(synth_frames), "-o", str(tmp_path / "run"), "-q", "--end", "2", *args]
    sets = [a for item in FAST for a in ("--set", item)]
    res = subprocess.run(
        [sys.executable, "-c", code, *argv, *sets],
        cwd=Path(__file__).resolve().parents[2], capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.stdout.strip().splitlines()[-1] == str(server), res.stderr
