"""``nid synth`` and ``nid demo`` from the command line."""

import re

import pytest
import yaml

from nidtools.artifacts import FramesReader
from nidtools.config import resolve_config
from nidtools.evaluate import run_evaluate
from tests.helpers.cli import assert_one_line_error, run_nid


def test_synth_writes_a_tum_sequence_with_ground_truth(capsys, tmp_path):
    out = tmp_path / "seq"
    code, stdout, err = run_nid(
        capsys,
        "synth",
        out,
        "--frames",
        "4",
        "--width",
        "80",
        "--height",
        "60",
        "--actors",
        "1",
        "--seed",
        "2",
    )
    assert code == 0, err
    assert "wrote 4 frames" in stdout
    for name in (
        "rgb.txt",
        "depth.txt",
        "groundtruth.txt",
        "intrinsics.yaml",
        "mesh.ply",
        "mesh_seen.ply",
        "actors.txt",
        "synth.yaml",
    ):
        assert (out / name).is_file(), name
    assert len(list((out / "masks").iterdir())) == 4
    assert len(list((out / "static" / "depth").iterdir())) == 4
    stored = yaml.safe_load((out / "synth.yaml").read_text())
    assert stored["synth"]["seed"] == 2 and stored["synth"]["actors"] == 1
    assert len((out / "actors.txt").read_text().splitlines()) == 1 + 4


def test_synth_presets_and_bad_values(capsys, tmp_path):
    code, _, err = run_nid(
        capsys,
        "synth",
        tmp_path / "s",
        "--config",
        "synth-static",
        "--frames",
        "2",
        "--width",
        "32",
        "--height",
        "24",
        "-q",
    )
    assert code == 0, err
    assert (tmp_path / "s" / "actors.txt").read_text().count("\n") == 1  # header only
    code, _, err = run_nid(capsys, "synth", tmp_path / "t", "--frames", "0")
    assert_one_line_error(code, err, "synth.frames = 0 is out of range: it must be in [1, inf)")


@pytest.mark.slow
def test_demo_runs_end_to_end(capsys, tmp_path):
    from tests.helpers.slam_frames import FAST

    out = tmp_path / "demo"
    sets = [x for item in FAST for x in ("--set", item)]
    code, stdout, err = run_nid(
        capsys, "demo", out, "--frames", "8", "--width", "160", "--height", "120", *sets
    )
    assert code == 0, err
    for stage in ("synth", "preprocess", "slam", "extract-mesh", "evaluate"):
        assert stage in stdout
    assert "ground-truth masks" in stdout  # says which segmenter it used, and why
    for name in ("traj.txt", "ckpt.pt", "mesh.ply", "metrics.json"):
        assert (out / name).is_file()
    # The figures it prints are those of the run, recomputed here from its files ...
    found = re.search(
        r"ATE RMSE ([\d.]+) cm; mesh accuracy ([\d.]+) cm, completion ([\d.]+) cm, "
        r"completion ratio ([\d.]+)%",
        stdout,
    )
    assert found, stdout
    ate_cm, acc_cm, comp_cm, ratio = map(float, found.groups())
    seq = next(p for p in out.iterdir() if (p / "mesh_seen.ply").is_file())
    again = run_evaluate(
        resolve_config(), [out / "traj.txt"], seq / "groundtruth.txt",
        mesh=out / "mesh.ply", gt_mesh=seq / "mesh_seen.ply",
    )  # fmt: skip
    assert ate_cm == pytest.approx(100 * again.trajectories[0].ate_trans_m.rmse, abs=0.006)
    assert acc_cm == pytest.approx(again.reconstruction.accuracy_cm, abs=0.006)
    assert comp_cm == pytest.approx(again.reconstruction.completion_cm, abs=0.006)
    assert ratio == pytest.approx(again.reconstruction.completion_ratio_pct, abs=0.06)
    # ... and near what they were when this was written (8 frames at 160x120: 0.64 cm ATE;
    # mesh 6.4 cm accuracy, 11.9 cm completion, 34.5% within 5 cm, from so few views).
    assert 0 < ate_cm < 1.0
    assert acc_cm < 8.0 and comp_cm < 15.0 and ratio > 28.0
    with FramesReader(out / "frames.h5") as r:
        assert len(r) == 8
        assert r.attrs["segmenter"] == "masks"
        assert any(f.mask.any() for f in r)
