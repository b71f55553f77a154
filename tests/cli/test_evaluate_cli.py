"""``nid evaluate`` end to end: tables, JSON, plot, config layers, and every bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nidtools.geometry import pose_from_quat_xyzw
from nidtools.trajectory import Trajectory
from tests.helpers import synthetic_trajectories as synthetic
from tests.helpers.cli import assert_one_line_error, run_nid
from tests.helpers.evo_reference import evo_metrics
from tests.helpers.meshes import looking_down, plane


def _helix(n=200, t0=1000.0):
    t = np.arange(n) / 30.0
    xyz = np.stack([np.cos(0.5 * t), np.sin(0.5 * t), 0.1 * t], axis=1)
    q = Rotation.from_euler("zyx", np.stack([0.5 * t, 0.2 * np.sin(t), 0.1 * t], 1)).as_quat()
    return Trajectory(t0 + t, pose_from_quat_xyzw(xyz, q))


@pytest.fixture
def files(tmp_path):
    """gt.txt, an exact copy in another frame (a.txt), and a noisy one (b.txt)."""
    gt = _helix()
    rng = np.random.default_rng(0)
    G = synthetic.random_sim3(rng)
    exact = Trajectory(gt.timestamps_s + 0.004, synthetic.apply_sim3(G, gt.T_world_cam))
    noisy_T = synthetic.perturb(gt.T_world_cam, gt.timestamps_s - 1000, rng, noise_m=0.02)
    noisy = Trajectory(gt.timestamps_s[::2] - 0.003, noisy_T[::2])
    return {
        "gt": synthetic.write(tmp_path / "gt.txt", gt),
        "a": synthetic.write(tmp_path / "a.txt", exact),
        "b": synthetic.write(tmp_path / "b.txt", noisy),
        "dir": tmp_path,
    }


def test_table_json_and_plot_for_two_estimates(capsys, files):
    out, png = files["dir"] / "m" / "metrics.json", files["dir"] / "traj.png"
    code, stdout, err = run_nid(
        capsys, "evaluate", files["a"], files["b"], "--gt", files["gt"], "-o", out, "--plot", png
    )
    assert code == 0, err
    lines = stdout.splitlines()
    rows = [ln for ln in lines if ln.startswith(str(files["a"])) or ln.startswith(str(files["b"]))]
    assert len(rows) == 6  # an ATE, an RPE and a motion row each
    assert "200/200 (100.0%)" in rows[0] and "100/100 (100.0%)" in rows[1]
    assert "by timestamp within 0.02 s (evo's rule)" in lines[0]
    assert "SE(3)-aligned (Umeyama)" in stdout and "RPE, delta 1 frames" in stdout
    doc = json.loads(out.read_text())
    assert doc["format"] == "nid-evaluate" and doc["version"] == 1
    conv = doc["conventions"]
    assert (conv["match"], conv["max_diff_s"], conv["align"], conv["align_first"]) == (
        "time",
        0.02,
        "se3",
        None,
    )
    assert (conv["delta"], conv["delta_unit"], conv["pairs"]) == (1.0, "f", "consecutive")
    a, b = doc["trajectories"]
    assert a["poses"]["matched"] == 200 and a["poses"]["unmatched_estimate"] == 0
    assert a["ate"]["trans_m"]["rmse"] < 1e-6 and a["rpe"]["trans_m"]["max"] < 1e-6
    assert b["poses"]["estimate_poses"] == 100 and b["poses"]["unmatched_gt"] == 100
    # The numbers are evo's (its Python API on the same files, to 1e-6), not a range.
    evo_b = evo_metrics(files["gt"], files["b"])
    for group, key in (("ate", "trans_m"), ("ate", "rot_deg"), ("rpe", "trans_m")):
        for stat in ("rmse", "mean", "max"):
            assert b[group][key][stat] == pytest.approx(evo_b[f"{group}_{key}"][stat], abs=1e-6)
    assert b["ate"]["trans_m"]["rmse"] > 0.005  # the 2 cm noise is there to find
    assert set(b["ate"]["rot_deg"]) == {"rmse", "mean", "median", "std", "min", "max"}
    assert doc["config"]["evaluate"]["max_diff_s"] == 0.02
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {out}" in stdout and f"wrote {png}" in stdout


def test_flags_config_files_set_and_quiet(capsys, files, tmp_path):
    cfg = tmp_path / "eval.yaml"
    cfg.write_text("evaluate:\n  align: sim3\n  delta: 5\n")
    out = tmp_path / "m.json"
    code, stdout, err = run_nid(
        capsys,
        "evaluate",
        files["b"],
        "--gt",
        files["gt"],
        "--config",
        cfg,
        "--set",
        "evaluate.max_diff_s=0.01",
        "--delta-unit",
        "s",
        "--delta",
        "1",
        "-o",
        out,
        "-q",
    )
    assert code == 0, err
    assert stdout == ""
    doc = json.loads(out.read_text())
    conv = doc["conventions"]
    assert (conv["align"], conv["max_diff_s"], conv["delta"], conv["delta_unit"]) == (
        "sim3",
        0.01,
        1.0,
        "s",
    )
    assert conv["pairs"] == "all"  # the TUM rule for seconds
    assert doc["config"]["presets"] == [str(cfg)]
    assert doc["trajectories"][0]["alignment"]["scale"] != 1.0


def test_nice_slam_convention_matrix_files_by_index(capsys, tmp_path):
    gt = _helix(100)
    gt_path = synthetic.write_matrix(tmp_path / "traj.txt", gt.T_world_cam, 4)
    est = synthetic.apply_sim3(synthetic.random_sim3(np.random.default_rng(1)), gt.T_world_cam)
    est_path = synthetic.write_matrix(tmp_path / "est.txt", est, 3)
    out = tmp_path / "m.json"
    code, stdout, err = run_nid(capsys, "evaluate", est_path, "--gt", gt_path, "-o", out)
    assert code == 0, err
    assert "poses paired by index" in stdout
    t = json.loads(out.read_text())["trajectories"][0]
    assert t["format"] == "kitti" and t["poses"]["mode"] == "index"
    assert t["ate"]["trans_m"]["max"] < 1e-9


def test_warnings_are_one_line_and_do_not_fail(capsys, files, tmp_path):
    text = files["b"].read_text().splitlines()
    text[5] = text[5].rsplit(" ", 1)[0] + " 3.0"  # qw = 3: not a unit quaternion
    bad = tmp_path / "nonunit.txt"
    bad.write_text("\n".join(text) + "\n")
    code, _, err = run_nid(capsys, "evaluate", bad, "--gt", files["gt"])
    assert code == 0
    assert err.count("\n") == 1 and err.startswith("warning: estimate") and "not unit" in err
    late = tmp_path / "late.txt"  # half of it after the ground truth ends
    gt = _helix()
    synthetic.write(late, Trajectory(gt.timestamps_s + 200 / 30 / 2, gt.T_world_cam))
    code, stdout, err = run_nid(capsys, "evaluate", late, "--gt", files["gt"])
    assert code == 0
    assert "warning: " in err and "(50.0%) matched a ground-truth pose" in err
    assert "100/200 (50.0%)" in stdout


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("", "holds no poses"),
        ("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n", "line 2: 7 columns, expected 8"),
        ("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n", "timestamps do not increase at pose 1"),
        ("5.0 0 0 0 0 0 0 1\n6.0 1 0 0 0 0 0 1\n", "no pose of"),
    ],
    ids=["empty", "columns", "non-monotonic", "no-match"],
)
def test_bad_estimates_are_one_line_errors(capsys, files, tmp_path, content, match):
    est = tmp_path / "est.txt"
    est.write_text(content)
    code, stdout, err = run_nid(
        capsys, "evaluate", est, "--gt", files["gt"], "-o", tmp_path / "o.json"
    )
    assert_one_line_error(code, err, match)
    assert not (tmp_path / "o.json").exists() and stdout == ""


def test_no_match_message_gives_the_nearest_difference(capsys, files, tmp_path):
    gt = _helix()
    est = synthetic.write(tmp_path / "est.txt", Trajectory(gt.timestamps_s + 0.31, gt.T_world_cam))
    code, _, err = run_nid(capsys, "evaluate", est, "--gt", files["gt"], "--max-diff", "0.0001")
    assert_one_line_error(code, err, "within 0.0001 s of a ground-truth pose: nearest")
    code, _, err = run_nid(capsys, "evaluate", est, "--gt", files["gt"], "--offset", "-0.31")
    assert code == 0, err


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["{a}"], "need a ground truth: give --gt"),
        (["--gt", "{gt}"], "no estimated trajectory"),
        ([], "nothing to evaluate"),
        (["{a}", "--gt", "{gt}", "--set", "evaluate.aling=sim3"], "did you mean 'align'"),
        (["{a}", "--gt", "{gt}", "--delta", "1.5"], "whole number of frames"),
        (["--mesh", "{a}"], "both --mesh and --gt-mesh"),
        (["--plot", "x.png", "--mesh", "{a}", "--gt-mesh", "{a}"], "--plot draws trajectories"),
        (["{a}", "--gt", "{dir}/missing.txt"], "does not exist"),
    ],
)
def test_usage_errors_are_one_line(capsys, files, args, match):
    argv = [a.format(a=files["a"], gt=files["gt"], dir=files["dir"]) for a in args]
    code, _, err = run_nid(capsys, "evaluate", *argv)
    assert_one_line_error(code, err, match)


def test_reconstruction_with_culling_and_depth_l1(capsys, tmp_path, tiny_tum):
    code, _, err = run_nid(
        capsys, "preprocess", tiny_tum, "-o", tmp_path / "run", "--masks-dir", "masks", "-q"
    )
    assert code == 0, err
    plane(3.0, 3.0, z=0.02, edge=0.05).export(tmp_path / "rec.ply")
    plane(3.0, 3.0, edge=0.05).export(tmp_path / "gt.ply")
    poses = Trajectory(np.array([0.0, 1.0]), np.stack([looking_down(1.0), looking_down(1.2)]))
    synthetic.write(tmp_path / "poses.txt", poses)
    out = tmp_path / "m.json"
    code, stdout, err = run_nid(
        capsys,
        "evaluate",
        "--mesh",
        tmp_path / "rec.ply",
        "--gt-mesh",
        tmp_path / "gt.ply",
        "--gt-traj",
        tmp_path / "poses.txt",
        "--frames-file",
        tmp_path / "run" / "frames.h5",
        "--samples",
        "20000",
        "--depth-l1",
        "2",
        "-o",
        out,
    )
    assert code == 0, err
    assert "culled to 2 ground-truth frusta" in stdout and "depth L1 2.000 cm" in stdout
    rec = json.loads(out.read_text())["reconstruction"]
    assert rec["culled"] and 0 < rec["kept_face_share"] < 1 and rec["samples"] == 20000
    assert 2.0 < rec["accuracy_cm"] < 2.6  # 2 cm, plus the spacing of 20000 samples on 9 m2
    assert rec["depth_l1_cm"] == pytest.approx(2.0, abs=1e-3)
    assert json.loads(out.read_text())["trajectories"] == []
    # --frames, its old name, still works, with a warning.
    code, stdout, err = run_nid(
        capsys, "evaluate", "--mesh", tmp_path / "rec.ply", "--gt-mesh", tmp_path / "gt.ply",
        "--gt-traj", tmp_path / "poses.txt", "--frames", tmp_path / "run" / "frames.h5",
        "--samples", "2000",
    )  # fmt: skip
    assert code == 0 and "culled to 2" in stdout, err
    assert (
        err.strip()
        == "warning: --frames is now --frames-file (--frames is a count in synth and demo)"
    )
    # Without --frames-file the intrinsics come from the config, or culling cannot run.
    base = ["evaluate", "--mesh", tmp_path / "rec.ply", "--gt-mesh", tmp_path / "gt.ply"]
    base += ["--gt-traj", tmp_path / "poses.txt", "--samples", "2000"]
    code, _, err = run_nid(capsys, *base)
    assert_one_line_error(code, err, "need intrinsics")
    code, stdout, err = run_nid(capsys, *base, "--config", "replica")
    assert code == 0 and "culled to 2" in stdout, err
    code, stdout, err = run_nid(capsys, *base, "--no-cull")
    assert code == 0 and "not culled" in stdout, err
