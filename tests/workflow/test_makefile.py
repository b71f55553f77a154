"""examples/Makefile: the whole chain per sequence, loud when DATA matches nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from nidtools.evaluate.summary import read_csv
from tests.helpers.workflow import nid_command

REPO = Path(__file__).resolve().parents[2]
MAKEFILE = REPO / "examples" / "Makefile"

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="no make")


def make(tmp_path: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = ["make", "-f", str(MAKEFILE), "-C", str(tmp_path), f"NID={nid_command()}", *args]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if check and res.returncode != 0:
        pytest.fail(f"make failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    return res


def test_no_matching_sequence_fails_loudly(tmp_path):
    (tmp_path / "empty").mkdir()
    res = make(tmp_path, "DATA=empty", check=False)
    assert res.returncode != 0
    assert "no sequence folder matches empty/*" in res.stderr


def test_a_wrong_model_is_named_before_any_work(tmp_path):
    (tmp_path / "data" / "a").mkdir(parents=True)
    res = make(tmp_path, "DATA=data", "MODEL=nowhere/yolo.onnx", check=False)
    assert res.returncode != 0
    assert "model nowhere/yolo.onnx not found" in res.stderr
    assert not (tmp_path / "run").exists()


QUICK = "SET=mesh.voxel_m=0.05 evaluate.samples=20000"
"""A quick coarse mesh and mesh metrics, for every stage."""


@pytest.mark.slow
def test_the_chain_runs_per_sequence_in_parallel_and_reruns_nothing(tmp_path):
    # "c" has 2 frames: too few to evaluate, it is warned about and left out, and the
    # others go on (it used to stop the whole make at its evaluate).
    for name, seed, frames in (("a", 0, 4), ("b", 1, 4), ("c", 2, 2)):
        subprocess.run(
            [nid_command(), "synth", tmp_path / "data" / name, "--frames", str(frames),
             "--width", "128", "--height", "96", "--actors", "0", "--seed", str(seed), "-q"],
            check=True,
        )  # fmt: skip
    res = make(tmp_path, "DATA=data", QUICK, "END=3", "-j2")
    assert "warning: c has 2 tracked frame(s), too few to evaluate" in res.stderr
    assert not (tmp_path / "run" / "c" / "metrics.json").exists()
    rows = read_csv(tmp_path / "run" / "summary.csv")
    assert [r["sequence"] for r in rows] == ["a", "b"]
    assert [r["frames"] for r in rows] == ["3", "3"]  # END: one past the last frame
    for r in rows:  # the table copies each run's own report
        doc = json.loads((tmp_path / "run" / r["sequence"] / "metrics.json").read_text())
        assert float(r["ate_cm"]) == pytest.approx(
            100 * doc["trajectories"][0]["ate"]["trans_m"]["rmse"]
        )
        # 0.27 and 0.11 cm, 6.3 cm mesh accuracy measured (3 frames, 128x96, 5 cm voxels)
        assert 0 < float(r["ate_cm"]) < 1.0 and 0 < float(r["accuracy_cm"]) < 9.0
    for name in ("frames.h5", "traj.txt", "ckpt.pt", "log.jsonl", "mesh.ply", "metrics.json"):
        assert (tmp_path / "run" / "a" / name).exists(), name
    res = make(tmp_path, "DATA=data", QUICK, "END=3", "-q", check=False)
    assert res.returncode == 0  # -q: 0 means everything is up to date
