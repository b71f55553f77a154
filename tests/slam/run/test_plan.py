"""What a ``nid slam`` call is given, read as a user means it: a run folder for FRAMES, a
dataset folder refused with the command that makes frames, a finished run's resume that
says so, a resume kept in its own folder, and advice that never goes in a circle."""

from __future__ import annotations

import signal

import pytest

from nidtools.artifacts.lock import check_free, output_lock
from nidtools.errors import ArtifactError, StopNow
from nidtools.slam import run_slam
from nidtools.slam.run.pipeline import _StopRequest
from nidtools.slam.run.plan import RunComplete, clear_earlier_run, plan_run
from tests.helpers.cli import run_nid


def test_a_run_folder_stands_for_its_frames_file(synth_frames):
    plan = plan_run(synth_frames.parent, None, None)
    assert plan.frames_path == synth_frames.parent / "frames.h5"
    assert plan.out_dir == synth_frames.parent


def test_a_dataset_folder_is_refused_with_the_command_that_makes_frames(tiny_tum):
    with pytest.raises(ArtifactError, match=r"dataset folder.*run `nid preprocess .*tiny`"):
        plan_run(tiny_tum, None, None)
    with pytest.raises(ArtifactError, match=r"without frames\.h5"):
        plan_run(tiny_tum / "rgb", None, None)  # a folder of neither kind


def test_resume_goes_on_in_its_own_folder_and_a_finished_run_says_so(
    synth_frames, fast_config, tmp_path, capsys
):
    out = tmp_path / "run"
    run_slam(synth_frames, out, fast_config, progress=False, end=3)
    with pytest.raises(ArtifactError, match="goes on in its own folder"):
        plan_run(None, tmp_path / "other", out / "ckpt.pt")
    assert plan_run(None, None, out / "ckpt.pt").out_dir == out  # unfinished: it goes on
    run_slam(synth_frames, out, fast_config, progress=False, resume=out / "ckpt.pt")
    with pytest.raises(RunComplete, match="finished run"):
        plan_run(None, None, out / "ckpt.pt")
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    code, stdout, err = run_nid(capsys, "slam", "--resume", out / "ckpt.pt")
    assert code == 0, err
    assert "nothing to resume" in stdout
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before  # nothing rewritten


def test_advice_to_resume_only_where_there_is_a_checkpoint(tmp_path):
    (tmp_path / "traj.txt").write_text("# nid slam\n")
    with pytest.raises(ArtifactError, match="no checkpoint was written") as exc:
        clear_earlier_run(tmp_path, overwrite=False)
    assert "--resume" not in str(exc.value)
    (tmp_path / "ckpt.pt").write_bytes(b"")
    with pytest.raises(ArtifactError, match="--resume"):
        clear_earlier_run(tmp_path, overwrite=False)


def test_a_second_signal_says_what_is_left_to_go_on_from(tmp_path):
    stop = _StopRequest(tmp_path / "ckpt.pt")
    stop._handle(signal.SIGINT, None)
    with pytest.raises(StopNow, match="no checkpoint was written yet: rerun with --overwrite"):
        stop._handle(signal.SIGINT, None)
    (tmp_path / "ckpt.pt").write_bytes(b"")
    with pytest.raises(StopNow, match="nid slam --resume"):
        stop._handle(signal.SIGINT, None)


def test_a_busy_folder_is_refused_before_any_work(tmp_path):
    check_free(tmp_path)  # no lock file: free
    with output_lock(tmp_path, "nid slam"):
        with pytest.raises(ArtifactError, match="in use by process"):
            check_free(tmp_path)
    check_free(tmp_path)  # released
