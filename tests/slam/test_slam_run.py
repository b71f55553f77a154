"""``nid slam`` end to end on a small synthetic sequence: accuracy, outputs, resume, bad input."""

import json

import h5py
import numpy as np
import pytest
import torch

from nidtools.config import resolve_config
from nidtools.errors import ArtifactError
from nidtools.evaluate import evaluate_trajectory
from nidtools.mesh import extract_mesh
from nidtools.slam import run_slam
from nidtools.slam.checkpoint import load_checkpoint
from nidtools.trajectory import read_tum_trajectory
from tests.slam.conftest import FAST, make_frames

pytestmark = pytest.mark.slow


def _gt(frames_path):
    return read_tum_trajectory(frames_path.parent.parent / "seq" / "groundtruth.txt")


def test_tracks_maps_and_writes_its_outputs(synth_frames, fast_config, tmp_path):
    out = tmp_path / "run"
    summary = run_slam(synth_frames, out, fast_config, progress=False)
    assert summary.tracked == 16 and summary.skipped == 0 and summary.keyframes >= 1
    est = read_tum_trajectory(out / "traj.txt")
    assert len(est) == 16
    res = evaluate_trajectory(est, _gt(synth_frames), resolve_config().evaluate)
    assert res.ate_trans_m.rmse < 0.01  # metres, on 16 frames at 160x120
    # The output frame is the ground truth's: the first pose is the ground truth's.
    np.testing.assert_allclose(est.T_world_cam[0], _gt(synth_frames).T_world_cam[0], atol=1e-6)
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(records) == 16 and all("t_track_s" in r for r in records)
    assert records[0]["keyframe"] is True
    payload = load_checkpoint(out / "ckpt.pt")
    assert payload["state"]["next_frame"] == 16
    mesh = extract_mesh(out / "ckpt.pt", out / "mesh.ply", fast_config.mesh)
    assert mesh.faces > 1000 and mesh.faces < mesh.faces_before_culling


def test_interrupted_and_resumed_run_equals_an_uninterrupted_one(
    synth_frames, fast_config, tmp_path
):
    run_slam(synth_frames, tmp_path / "a", fast_config, deterministic=True, progress=False)
    run_slam(
        synth_frames, tmp_path / "b", fast_config, deterministic=True, progress=False, stop_after=7
    )
    assert len(read_tum_trajectory(tmp_path / "b" / "traj.txt")) == 7
    summary = run_slam(
        synth_frames,
        tmp_path / "b",
        fast_config,
        resume=tmp_path / "b" / "ckpt.pt",
        deterministic=True,
        progress=False,
    )
    assert summary.resumed_from == 7
    a = (tmp_path / "a" / "traj.txt").read_text().splitlines()
    b = (tmp_path / "b" / "traj.txt").read_text().splitlines()
    assert a == b  # bit for bit, as printed


def test_refuses_a_checkpoint_of_another_sequence_or_config(synth_frames, fast_config, tmp_path):
    run_slam(synth_frames, tmp_path / "a", fast_config, progress=False, stop_after=2)
    other = make_frames(tmp_path / "other", seed=3, frames=4)
    with pytest.raises(ArtifactError, match="another sequence"):
        run_slam(
            other, tmp_path / "c", fast_config, resume=tmp_path / "a" / "ckpt.pt", progress=False
        )
    changed = resolve_config(overrides=[*FAST, "slam.mapping.iters=4"])
    with pytest.raises(ArtifactError, match=r"another slam config \(slam\.mapping\.iters differ\)"):
        run_slam(
            synth_frames, tmp_path / "d", changed, resume=tmp_path / "a" / "ckpt.pt", progress=False
        )
    # Only the resumable keys may differ.
    relaxed = resolve_config(overrides=[*FAST, "slam.checkpoint_every=7"])
    run_slam(
        synth_frames,
        tmp_path / "a",
        relaxed,
        resume=tmp_path / "a" / "ckpt.pt",
        progress=False,
        stop_after=1,
    )


def test_refuses_foreign_and_newer_frames_files(tmp_path, fast_config, synth_frames):
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as h5:
        h5["x"] = 1
    with pytest.raises(ArtifactError, match=r"not a nidtools\.frames artifact"):
        run_slam(foreign, tmp_path / "o", fast_config, progress=False)
    newer = tmp_path / "newer.h5"
    newer.write_bytes(synth_frames.read_bytes())
    with h5py.File(newer, "a") as h5:
        h5.attrs["format_version"] = 99
    with pytest.raises(ArtifactError, match="newer than this nidtools reads"):
        run_slam(newer, tmp_path / "o", fast_config, progress=False)
    junk = tmp_path / "ckpt.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ArtifactError, match="not a readable nidtools checkpoint"):
        run_slam(synth_frames, tmp_path / "o", fast_config, resume=junk, progress=False)


def test_a_frame_without_valid_depth_is_skipped_and_logged(synth_frames, fast_config, tmp_path):
    broken = tmp_path / "frames.h5"
    broken.write_bytes(synth_frames.read_bytes())
    with h5py.File(broken, "a") as h5:
        h5["depth"][5] = 0.0
        h5["depth"][6] = np.nan
    summary = run_slam(broken, tmp_path / "o", fast_config, progress=False, stop_after=9)
    assert summary.skipped == 2 and summary.tracked == 7
    traj = read_tum_trajectory(tmp_path / "o" / "traj.txt")
    assert len(traj) == 7 and np.isfinite(traj.T_world_cam).all()
    records = [json.loads(line) for line in (tmp_path / "o" / "log.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records if r["skipped"]] == [5, 6]


def test_a_diverging_step_never_reaches_the_map_or_the_trajectory(
    synth_frames, fast_config, tmp_path, monkeypatch
):
    import nidtools.slam.mapper as mapper

    real = mapper.render
    calls = {"n": 0}

    def sometimes_nan(*args, **kwargs):
        out = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            out.depth = out.depth * torch.nan
        return out

    monkeypatch.setattr(mapper, "render", sometimes_nan)
    run_slam(synth_frames, tmp_path / "o", fast_config, progress=False, stop_after=6)
    records = [json.loads(line) for line in (tmp_path / "o" / "log.jsonl").read_text().splitlines()]
    assert sum(r["map_skipped_steps"] for r in records) > 0
    traj = read_tum_trajectory(tmp_path / "o" / "traj.txt")
    assert len(traj) == 6 and np.isfinite(traj.T_world_cam).all()
    state = load_checkpoint(tmp_path / "o" / "ckpt.pt")["state"]["map"]
    assert all(torch.isfinite(v).all() for v in state.values())
