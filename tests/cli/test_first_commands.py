"""The commands people type first, typed exactly as the README and the issue give them,
in a fresh folder: default outputs, ``--resume CKPT`` alone, ground truth in the run."""

from __future__ import annotations

import shlex
import shutil

import pytest

from nidtools.config import Config
from nidtools.evaluate import run_evaluate
from tests.helpers.cli import assert_one_line_error, run_nid


def _typed(capsys, line: str) -> tuple[int, str, str]:
    argv = shlex.split(line)
    assert argv[0] == "nid"
    return run_nid(capsys, *argv[1:])


def _ate_cm(stdout: str) -> float:
    """The ATE RMSE (cm) of the one estimate in ``nid evaluate``'s first (ATE) table."""
    row = next(ln for ln in stdout.splitlines() if ln.startswith("traj.txt "))
    return float(row.split()[3])


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """A short hand-held synthetic sequence with people, in the TUM layout."""
    from nidtools.config import resolve_config
    from nidtools.synth import run_synth

    root = tmp_path_factory.mktemp("data") / "fr3_walking_xyz"
    flags = {"synth.frames": 8, "synth.width": 160, "synth.height": 120}
    run_synth(root, resolve_config((), flags, ()), progress=False)
    return root


@pytest.fixture
def fresh_folder(tmp_path, monkeypatch, sequence):
    """A folder holding only ``tum/fr3_walking_xyz`` (a TUM-layout sequence), the
    current folder; one thread, as a job among others would have (no other change)."""
    shutil.copytree(sequence, tmp_path / "tum" / "fr3_walking_xyz")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    return tmp_path


def test_the_first_commands_run_as_typed_and_give_an_ate(capsys, fresh_folder, monkeypatch):
    code, out, err = _typed(capsys, "nid preprocess tum/fr3_walking_xyz")
    assert code == 0, err
    run = fresh_folder / "run" / "fr3_walking_xyz"
    assert "run/fr3_walking_xyz/frames.h5" in out and (run / "frames.h5").is_file()

    # A first run stopped early (as an interrupted one would be) ...
    code, out, err = _typed(capsys, "nid slam run/fr3_walking_xyz/frames.h5 --end 3")
    assert code == 0, err
    assert {"traj.txt", "ckpt.pt", "log.jsonl", "groundtruth.txt"} <= {
        p.name for p in run.iterdir()
    }
    # ... continued from inside the run folder with the checkpoint alone, and evaluated there.
    monkeypatch.chdir(run)
    code, out, err = _typed(capsys, "nid slam --resume ckpt.pt")
    assert code == 0, err
    assert "resumed at frame 3" in out
    assert len([ln for ln in (run / "traj.txt").read_text().splitlines() if ln[0] != "#"]) == 8
    code, out, err = _typed(capsys, "nid evaluate traj.txt --gt groundtruth.txt")
    assert code == 0, err
    ate = _ate_cm(out)
    # The run's ground truth is the dataset's: the same ATE as against the file itself.
    direct = run_evaluate(
        Config(), [run / "traj.txt"], fresh_folder / "tum" / "fr3_walking_xyz" / "groundtruth.txt"
    )
    assert ate == pytest.approx(100 * direct.trajectories[0].ate_trans_m.rmse, abs=5e-4)
    # 3.1 cm measured (8 frames at 160x120, people and no segmenter); a failure is metres.
    assert 0 < ate < 6.0
    code, out, err = _typed(capsys, "nid extract-mesh ckpt.pt")
    assert code == 0, err
    assert (run / "mesh.ply").is_file()
    # --gt also takes the frames file and the run folder.
    for gt in ("frames.h5", "."):
        code, out, err = _typed(capsys, f"nid evaluate traj.txt --gt {gt}")
        assert code == 0, err
        assert _ate_cm(out) == pytest.approx(ate, abs=5e-4)


def test_a_moved_run_folder_resumes_and_is_described_from_anywhere(capsys, fresh_folder):
    assert _typed(capsys, "nid preprocess tum/fr3_walking_xyz -q")[0] == 0
    assert _typed(capsys, "nid slam run/fr3_walking_xyz/frames.h5 --end 3 -q")[0] == 0
    shutil.move(fresh_folder / "run", fresh_folder / "elsewhere")
    code, out, err = _typed(capsys, "nid slam --resume elsewhere/fr3_walking_xyz/ckpt.pt")
    assert code == 0, err
    assert "resumed at frame 3" in out
    assert "elsewhere/fr3_walking_xyz/traj.txt" in out.splitlines()[-1]
    code, out, _ = _typed(capsys, "nid info elsewhere/fr3_walking_xyz")
    assert code == 0 and "from elsewhere/fr3_walking_xyz/frames.h5" in out


def test_a_resume_whose_frames_are_gone_says_how_to_go_on(capsys, fresh_folder):
    assert _typed(capsys, "nid preprocess tum/fr3_walking_xyz -o data -q")[0] == 0
    assert _typed(capsys, "nid slam data/frames.h5 -o out --end 2 -q")[0] == 0
    (fresh_folder / "data" / "frames.h5").unlink()
    code, _, err = _typed(capsys, "nid slam --resume out/ckpt.pt")
    assert_one_line_error(code, err, "give the frames file, `nid slam FRAMES --resume out/ckpt.pt`")
    code, _, err = _typed(capsys, "nid slam")
    assert_one_line_error(code, err, "give FRAMES")


def test_default_outputs_are_what_the_help_says(capsys, fresh_folder):
    for command, says in (
        ("preprocess", "run/NAME"),
        ("slam", "the folder of FRAMES"),
        ("extract-mesh", "mesh.ply beside CKPT"),
    ):
        code, out, _ = run_nid(capsys, command, "--help")
        assert code == 0 and says in " ".join(out.split()), command
    # The dataset folder's own name, however it is written.
    from nidtools.preprocess import default_out_dir

    assert default_out_dir("tum/fr3_walking_xyz/") == default_out_dir("tum/fr3_walking_xyz")
    assert str(default_out_dir("tum/fr3_walking_xyz")) == "run/fr3_walking_xyz"
