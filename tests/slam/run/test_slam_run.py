"""``nid slam`` end to end on a small synthetic sequence: accuracy, outputs, resume, bad input."""

import json
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
import torch

from nidtools.artifacts import FramesReader
from nidtools.artifacts.frames import content_hash
from nidtools.config import resolve_config
from nidtools.errors import ArtifactError
from nidtools.evaluate import evaluate_trajectory
from nidtools.evaluate.reconstruction import evaluate_reconstruction
from nidtools.mesh import extract_mesh
from nidtools.slam import run_slam
from nidtools.slam.run.checkpoint import load_checkpoint
from nidtools.slam.tracking.frontends import FRONTENDS
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.slam_frames import FAST, make_frames
from tests.helpers.state import assert_same_state

pytestmark = pytest.mark.slow


def _seq(frames_path):
    """The synthetic sequence folder a frames file of :func:`make_frames` came from."""
    return frames_path.parent.parent / "seq"


def _gt(frames_path):
    return read_tum_trajectory(_seq(frames_path) / "groundtruth.txt")


def test_tracks_maps_and_writes_its_outputs(synth_frames, fast_config, tmp_path):
    out = tmp_path / "run"
    summary = run_slam(synth_frames, out, fast_config, progress=False)
    assert summary.tracked == 16 and summary.skipped == 0 and summary.keyframes >= 1
    est = read_tum_trajectory(out / "traj.txt")
    assert len(est) == 16
    res = evaluate_trajectory(est, _gt(synth_frames), resolve_config().evaluate)
    assert res.ate_trans_m.rmse < 0.005  # metres: 0.31 cm measured (16 frames at 160x120)
    # The output frame is the ground truth's: the first pose is the ground truth's.
    np.testing.assert_allclose(est.T_world_cam[0], _gt(synth_frames).T_world_cam[0], atol=1e-6)
    *records, closing = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(records) == 16 and all("t_track_s" in r for r in records)
    assert records[0]["keyframe"] is True
    # The call's figures close the log (bench_slam reads peak memory there).
    run = closing["run"]
    assert run["tracked"] == 16 and run["keyframes"] == summary.keyframes
    assert run["peak_rss_mb"] == round(summary.peak_rss_mb, 1) > 0
    payload = load_checkpoint(out / "ckpt.pt")
    assert payload["state"]["next_frame"] == 16
    mesh = extract_mesh(out / "ckpt.pt", out / "mesh.ply", fast_config.mesh)
    assert mesh.faces > 1000 and mesh.faces < mesh.faces_before_culling
    # The mesh against the part of the room the camera saw (mesh_seen.ply), NICE-SLAM's
    # metrics: 3.6 cm accuracy, 5.4 cm completion, 71% within 5 cm measured (4 cm voxels).
    rec = evaluate_reconstruction(
        out / "mesh.ply", _seq(synth_frames) / "mesh_seen.ply", resolve_config().evaluate
    )
    assert rec.accuracy_cm < 4.5 and rec.completion_cm < 6.5 and rec.completion_ratio_pct > 65


BUILT_IN_ATE_M = {"dense": 0.005, "hybrid": 0.005}
"""The built-in front-ends' accuracy on the synthetic room (about 3 mm measured)."""


@pytest.mark.parametrize("frontend", sorted(FRONTENDS))
def test_interrupted_and_resumed_run_equals_an_uninterrupted_one(frontend, synth_frames, tmp_path):
    """A run killed (SIGKILL: no handler runs) once a periodic checkpoint exists, then
    resumed from it, ends with the trajectory and the map of a run never interrupted, bit
    for bit: each front-end's caches are rebuilt from the keyframes, the random states
    and the optimiser's come from the checkpoint."""
    sets = [*FAST, f"slam.tracking.frontend={frontend}", "slam.checkpoint_every=4"]
    cfg = resolve_config(overrides=sets)
    run_slam(synth_frames, tmp_path / "a", cfg, deterministic=True, progress=False)
    if frontend in BUILT_IN_ATE_M:  # an accuracy bar for nidtools' own; a plug-in's
        est = read_tum_trajectory(tmp_path / "a" / "traj.txt")  # contract is the rest
        ate_m = evaluate_trajectory(est, _gt(synth_frames), cfg.evaluate).ate_trans_m.rmse
        assert ate_m < BUILT_IN_ATE_M[frontend]

    out = tmp_path / "b"
    args = [sys.executable, "-m", "nidtools.cli.main", "slam", str(synth_frames), "-o", str(out)]
    proc = subprocess.Popen(
        [*args, "--deterministic", "-q", *(x for o in sets for x in ("--set", o))],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.time() + 300
    while not (out / "ckpt.pt").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.kill()  # right after the first periodic checkpoint: frames 4 to 15 are not done
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read() if proc.stderr else ""
    stopped_at = load_checkpoint(out / "ckpt.pt")["state"]["next_frame"]
    assert 4 <= stopped_at < 16
    summary = run_slam(
        synth_frames, out, cfg, resume=out / "ckpt.pt", deterministic=True, progress=False
    )
    assert summary.resumed_from == stopped_at
    assert (tmp_path / "a" / "traj.txt").read_text() == (out / "traj.txt").read_text()
    a, b = (load_checkpoint(d / "ckpt.pt")["state"] for d in (tmp_path / "a", out))
    assert a["poses"].keys() == b["poses"].keys()
    assert all(torch.equal(a["poses"][i], b["poses"][i]) for i in a["poses"])
    assert a["map"].keys() == b["map"].keys()
    assert all(torch.equal(a["map"][k], b["map"][k]) for k in a["map"])


def test_offline_periodic_checkpoints_are_written_behind_and_hold_that_frame_s_state(
    synth_frames, tmp_path, monkeypatch
):
    """With a mapping process of its own, a periodic checkpoint neither waits for the map
    nor leaves the mapping process idle while it is written (fr1/rpy first 200: 3.3-3.7 ->
    2.0-2.1 s of idle mapping): a thread writes it, and what it holds is what a run
    stopped at that frame checkpoints, to the bit."""
    import shutil
    import threading

    from nidtools.slam.run import pipeline

    behind: list[int] = []
    save = pipeline._SlamRun._save

    def spy(self, st, T_out_world, has_map):
        save(self, st, T_out_world, has_map)
        if threading.current_thread().name == "nid-checkpoint":
            behind.append(st.next_frame)
            shutil.copy(self.ckpt_path, tmp_path / f"behind-{st.next_frame}.pt")

    monkeypatch.setattr(pipeline._SlamRun, "_save", spy)
    cfg = resolve_config(overrides=[*FAST, "slam.threads=2", "slam.checkpoint_every=4"])
    run_slam(synth_frames, tmp_path / "a", cfg, deterministic=True, progress=False)
    assert behind and all(n < 16 for n in behind)  # written mid-run, by the thread
    monkeypatch.undo()
    n = behind[0]
    run_slam(synth_frames, tmp_path / "b", cfg, deterministic=True, progress=False, end=n)
    a = load_checkpoint(tmp_path / f"behind-{n}.pt")
    b = load_checkpoint(tmp_path / "b" / "ckpt.pt")
    assert a["state"]["next_frame"] == n
    assert_same_state(a["state"], b["state"])


def test_refuses_a_checkpoint_of_another_sequence_or_config(synth_frames, fast_config, tmp_path):
    run_slam(synth_frames, tmp_path / "a", fast_config, progress=False, end=2)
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
        end=3,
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
    with FramesReader(synth_frames) as r:
        depth = np.stack([r.read_field("depth", i) for i in range(len(r))])
        r_color = {i: r.read_field("color", i) for i in (5, 6)}
    with h5py.File(broken, "a") as h5:
        # Sensor depth is stored in its uint16 units, where NaN cannot be; float32
        # metres (format 1, or no units) can hold one, which counts as invalid too.
        del h5["depth"]
        h5.create_dataset("depth", data=depth, chunks=(1, *depth.shape[1:]))
        h5["depth"][5] = 0.0
        h5["depth"][6] = np.nan
        # As a writer of such frames would have hashed them (edited ones are refused).
        for i in (5, 6):
            images = {"color": r_color[i], "depth": h5["depth"][i], "mask": h5["mask"][i]}
            h5["content_hash"][i] = content_hash(images)
    summary = run_slam(broken, tmp_path / "o", fast_config, progress=False, end=9)
    assert summary.skipped == 2 and summary.tracked == 7
    traj = read_tum_trajectory(tmp_path / "o" / "traj.txt")
    assert len(traj) == 7 and np.isfinite(traj.T_world_cam).all()
    records = [json.loads(line) for line in (tmp_path / "o" / "log.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records if r.get("skipped")] == [5, 6]
    assert records[-1]["run"]["skipped_reasons"] == {"no valid static depth": 2}


def _spoil_every_third(monkeypatch, module, name: str, spoil) -> dict[str, int]:
    """Patch ``module.name`` so that every third call's result goes through ``spoil``
    (which makes it non-finite); returns the call counter."""
    real = getattr(module, name)
    calls = {"n": 0}

    def sometimes_spoiled(*args, **kwargs):
        out = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            spoil(out)
        return out

    monkeypatch.setattr(module, name, sometimes_spoiled)
    return calls


def test_a_diverging_step_never_reaches_the_map_or_the_trajectory(
    synth_frames, fast_config, tmp_path, monkeypatch
):
    import nidtools.slam.mapping.mapper as mapper

    def nan_depth(out):
        out.depth = out.depth * torch.nan

    _spoil_every_third(monkeypatch, mapper, "render", nan_depth)
    # One thread: the map lives in this process, where the patch is.
    one_thread = resolve_config(overrides=[*FAST, "slam.threads=1"])
    run_slam(synth_frames, tmp_path / "o", one_thread, progress=False, end=6)
    records = [json.loads(line) for line in (tmp_path / "o" / "log.jsonl").read_text().splitlines()]
    assert sum(r.get("map_skipped_steps", 0) for r in records) > 0
    traj = read_tum_trajectory(tmp_path / "o" / "traj.txt")
    assert len(traj) == 6 and np.isfinite(traj.T_world_cam).all()
    state = load_checkpoint(tmp_path / "o" / "ckpt.pt")["state"]["map"]
    assert all(torch.isfinite(v).all() for v in state.values())


def test_a_diverging_alignment_never_reaches_the_trajectory_or_the_map(
    synth_frames, fast_config, tmp_path, monkeypatch
):
    """Tracking's own failure: every third dense alignment (of a frame, a keyframe pair
    for the pose graph, or an overlap probe) diverges to a NaN pose; nothing non-finite
    reaches traj.txt, the checkpoint's poses and keyframes, or the map."""
    import nidtools.slam.tracking.frontends.dense as dense

    def nan_pose(res):
        res.T_ref_cur = np.full((4, 4), np.nan)

    calls = _spoil_every_third(monkeypatch, dense, "align", nan_pose)
    one_thread = resolve_config(overrides=[*FAST, "slam.threads=1"])
    run_slam(synth_frames, tmp_path / "o", one_thread, progress=False, end=8)
    assert calls["n"] >= 8  # the patch was in the path of every frame
    traj = read_tum_trajectory(tmp_path / "o" / "traj.txt")
    assert len(traj) == 8 and np.isfinite(traj.T_world_cam).all()
    assert (
        evaluate_trajectory(traj, _gt(synth_frames), fast_config.evaluate).ate_trans_m.rmse < 0.02
    )
    state = load_checkpoint(tmp_path / "o" / "ckpt.pt")["state"]
    assert all(torch.isfinite(T).all() for T in state["poses"].values())
    assert all(torch.isfinite(k["T_world_cam"]).all() for k in state["keyframes"])
    assert all(torch.isfinite(v).all() for v in state["map"].values())


def test_the_map_and_trajectory_do_not_depend_on_where_mapping_runs(
    synth_frames, fast_config, tmp_path
):
    """One thread: the map in this process; two: in a mapping process beside tracking."""
    for threads in (1, 2):
        cfg = resolve_config(overrides=[*FAST, f"slam.threads={threads}"])
        summary = run_slam(
            synth_frames, tmp_path / str(threads), cfg, deterministic=True, progress=False
        )
        assert (summary.mapping_peak_rss_mb > 0) == (threads == 2)
    a = (tmp_path / "1" / "traj.txt").read_text()
    assert a == (tmp_path / "2" / "traj.txt").read_text()
    map_a = load_checkpoint(tmp_path / "1" / "ckpt.pt")["state"]["map"]
    map_b = load_checkpoint(tmp_path / "2" / "ckpt.pt")["state"]["map"]
    assert map_a.keys() == map_b.keys()
    assert all(torch.equal(map_a[k], map_b[k]) for k in map_a)


def test_runs_reproduce_and_the_trajectory_does_not_depend_on_the_threads(synth_frames, tmp_path):
    """What ``--deterministic``'s help says holds without it: the same ``--threads``
    twice gives the same trajectory and map bit for bit, and another thread count (two
    torch threads mapping instead of one) the same trajectory."""
    runs = {}
    for name, threads in (("a", 2), ("b", 2), ("c", 3)):
        cfg = resolve_config(overrides=[*FAST, f"slam.threads={threads}"])
        run_slam(synth_frames, tmp_path / name, cfg, progress=False)
        runs[name] = (
            (tmp_path / name / "traj.txt").read_text(),
            load_checkpoint(tmp_path / name / "ckpt.pt")["state"]["map"],
        )
    (traj_a, map_a), (traj_b, map_b), (traj_c, _) = runs["a"], runs["b"], runs["c"]
    assert traj_a == traj_b == traj_c
    assert all(torch.equal(map_a[k], map_b[k]) for k in map_a)


def test_the_pose_graph_moves_keyframes_and_the_trajectory_follows(synth_frames, tmp_path):
    """The same run with and without the pose graph: with it, keyframes sit millimetres
    away from where tracking's chain put them, the trajectory file follows them, and the
    trajectory is closer to the ground truth (0.49 against 0.53 cm measured)."""
    # At 160x120 (80x60 at the finest level used) and with sensor noise, about 28% of
    # a keyframe's pixels match another's within the gate: below the default 30%.
    runs = {}
    for enabled in (True, False):
        cfg = resolve_config(
            overrides=[
                *FAST,
                "slam.keyframes.strategy=every",
                "slam.keyframes.every_n=3",
                "slam.graph.min_inlier_share=0.2",
                f"slam.graph.enabled={str(enabled).lower()}",
            ]
        )
        out = tmp_path / str(enabled)
        run_slam(synth_frames, out, cfg, progress=False)
        state = load_checkpoint(out / "ckpt.pt")["state"]
        est = read_tum_trajectory(out / "traj.txt")
        ate = evaluate_trajectory(est, _gt(synth_frames), resolve_config().evaluate)
        runs[enabled] = (state, est, ate.ate_trans_m.rmse)
    state, est, ate_graph = runs[True]
    chain, _, ate_chain = runs[False]
    n_kf = len(state["keyframes"])
    assert n_kf >= 5 and len(chain["keyframes"]) == n_kf
    assert len(state["edges"]) > n_kf - 1  # more than the tracking chain
    assert len(chain["edges"]) == 0
    moved = [
        np.linalg.norm(a["T_world_cam"][:3, 3].numpy() - b["T_world_cam"][:3, 3].numpy())
        for a, b in zip(state["keyframes"], chain["keyframes"], strict=True)
    ]
    assert moved[0] == 0  # the first keyframe anchors the graph
    assert min(moved[1:]) > 1e-3  # every later one moved by more than a millimetre
    # The file holds the moved poses (it was rewritten once the graph moved them) ...
    np.testing.assert_allclose(
        est.T_world_cam, np.stack([T.numpy() for T in state["poses"].values()]), atol=1e-6
    )
    # ... and the graph helped.
    assert ate_graph < ate_chain < 0.01


def test_a_checkpoint_of_an_older_format_is_refused_for_resume(synth_frames, fast_config, tmp_path):
    run_slam(synth_frames, tmp_path / "a", fast_config, progress=False, end=3)
    payload = torch.load(tmp_path / "a" / "ckpt.pt", weights_only=True)
    payload["format_version"] = 1
    torch.save(payload, tmp_path / "old.pt")
    with pytest.raises(ArtifactError, match=r"older nidtools \(format version 1\).*afresh"):
        run_slam(
            synth_frames, tmp_path / "b", fast_config, resume=tmp_path / "old.pt", progress=False
        )
