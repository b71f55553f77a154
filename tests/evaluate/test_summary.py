"""The table over many runs: numbers copied from metrics.json, time from log.jsonl."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nidtools.errors import ArtifactError
from nidtools.evaluate.summary import (
    collect,
    markdown_text,
    read_csv,
    seconds_per_frame,
    write_csv,
)


def _metrics(path, ate_m=0.012, with_mesh=True):
    doc = {
        "format": "nid-evaluate",
        "version": 1,
        "trajectories": [
            {
                "poses": {"matched": 3},
                "ate": {"trans_m": {"rmse": ate_m}, "rot_deg": {"rmse": 0.5}},
                "rpe": {"trans_m": {"rmse": 0.002}, "rot_deg": {"rmse": 0.1}},
            }
        ],
        "reconstruction": {"accuracy_cm": 1.5, "completion_cm": 2.0, "completion_ratio_pct": 90.0}
        if with_mesh
        else None,
    }
    path.mkdir(parents=True, exist_ok=True)
    (path / "metrics.json").write_text(json.dumps(doc))


def _log(path, t_walls):
    lines = [json.dumps({"frame": i, "t_wall_s": t}) for i, t in t_walls]
    (path / "log.jsonl").write_text("\n".join(lines) + "\n")


def test_seconds_per_frame_sums_resumed_segments_and_counts_redone_frames_once(tmp_path):
    tmp_path.mkdir(exist_ok=True)
    # frames 0-3 in 4 s, killed; resumed at 2: frames 2-5 in 6 s (its clock restarts).
    _log(tmp_path, [(0, 1.0), (1, 2.0), (2, 3.0), (3, 4.0), (2, 1.5), (3, 3.0), (4, 4.5), (5, 6.0)])
    with open(tmp_path / "log.jsonl", "a") as f:
        f.write('{"frame": 6, "t_wa')  # a line cut by a kill
    assert seconds_per_frame(tmp_path / "log.jsonl") == (6, pytest.approx(10.0 / 6))
    assert seconds_per_frame(tmp_path / "missing.jsonl") is None


def test_rows_copy_the_report_and_are_named_by_their_folders(tmp_path):
    _metrics(tmp_path / "res" / "b" / "full", ate_m=0.02)
    _metrics(tmp_path / "res" / "a" / "full")
    _metrics(tmp_path / "res" / "a" / "no_masks", with_mesh=False)
    _log(tmp_path / "res" / "a" / "full", [(0, 0.5), (1, 1.0)])
    rows = collect(
        [tmp_path / "res" / d for d in ("b/full", "a/no_masks", "a/full")], variants=True
    )
    assert [(r.sequence, r.variant) for r in rows] == [
        ("a", "full"), ("a", "no_masks"), ("b", "full"),
    ]  # fmt: skip
    a = rows[0]
    assert a.ate_cm == pytest.approx(1.2) and a.rpe_trans_cm == pytest.approx(0.2)
    assert a.accuracy_cm == 1.5 and a.completion_ratio_pct == 90.0
    assert a.frames == 2 and a.s_per_frame == pytest.approx(0.5)
    assert rows[1].accuracy_cm is None and rows[1].s_per_frame is None and rows[1].frames == 3
    # One run per sequence: the folder is the sequence.
    (single,) = collect([tmp_path / "res" / "b" / "full"])
    assert (single.sequence, single.variant) == ("full", "default")


def test_csv_keeps_full_precision_and_markdown_rounds(tmp_path):
    _metrics(tmp_path / "r" / "s" / "v", ate_m=0.0123456789, with_mesh=False)
    rows = collect([tmp_path / "r" / "s" / "v"], variants=True)
    write_csv(rows, tmp_path / "t.csv")
    (back,) = read_csv(tmp_path / "t.csv")
    assert float(back["ate_cm"]) == pytest.approx(1.23456789, rel=1e-12)
    assert back["accuracy_cm"] == ""
    md = markdown_text(rows).splitlines()
    assert md[0].startswith("| sequence | variant |") and "| 1.23 |" in md[2] and "| - |" in md[2]


def test_a_missing_or_foreign_report_is_refused(tmp_path):
    with pytest.raises(ArtifactError, match="does not exist"):
        collect([tmp_path / "nothing"])
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "metrics.json").write_text('{"format": "other", "version": 1}')
    with pytest.raises(ArtifactError, match="not a nid-evaluate"):
        collect([tmp_path / "x"])
    (tmp_path / "x" / "metrics.json").write_text('{"format": "nid-evaluate", "version": 99}')
    with pytest.raises(ArtifactError, match="newer"):
        collect([tmp_path / "x"])


def _line_run(tmp_path, name: str, collinear: bool):
    """A real ``nid evaluate`` report of a run whose camera moved along a line (the
    rotation fit is then free about it) or around a curve (it is pinned)."""
    from scipy.spatial.transform import Rotation

    from nidtools.config import Config
    from nidtools.evaluate import run_evaluate
    from nidtools.trajectory import Trajectory, write_tum_trajectory

    n = 40
    t = np.arange(n) * 0.1
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = 0.05 * np.arange(n)
    poses[:, 1, 3] = 0.002 * np.sin(np.arange(n))  # off the line by millimetres
    if not collinear:
        poses[:, 1, 3] = 0.3 * np.sin(np.arange(n) / 6.0)
        poses[:, 2, 3] = 0.2 * np.cos(np.arange(n) / 5.0)
    rng = np.random.default_rng(0)
    est = poses.copy()
    est[:, :3, 3] += rng.normal(0, 0.002, (n, 3))
    est[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.004, (n, 3))).as_matrix()
    run = tmp_path / name
    run.mkdir()
    write_tum_trajectory(run / "gt.txt", Trajectory(t, poses))
    write_tum_trajectory(run / "traj.txt", Trajectory(t, est))
    run_evaluate(Config(), [run / "traj.txt"], run / "gt.txt").write_json(run / "metrics.json")
    return run


def test_an_unreliable_rotation_ate_is_marked_in_every_table(tmp_path):
    """evaluate's own flag (a fit that leaves the rotation free) reaches the summary:
    a mark and a note in Markdown, a column in CSV; the value is kept, not hidden."""
    runs = [_line_run(tmp_path, "line", True), _line_run(tmp_path, "curve", False)]
    rows = {r.sequence: r for r in collect(runs)}
    assert rows["line"].ate_rot_unreliable is True
    assert rows["curve"].ate_rot_unreliable is False
    md = markdown_text(list(rows.values()))
    (line_row,) = [ln for ln in md.splitlines() if ln.startswith("| line ")]
    (curve_row,) = [ln for ln in md.splitlines() if ln.startswith("| curve ")]
    assert f"| {rows['line'].ate_rot_deg:.2f}\\* |" in line_row
    assert "\\*" not in curve_row
    assert md.rstrip().splitlines()[-1].startswith("\\* rotation ATE unreliable")
    write_csv(list(rows.values()), tmp_path / "t.csv")
    assert {r["sequence"]: r["ate_rot_unreliable"] for r in read_csv(tmp_path / "t.csv")} == {
        "line": "True",
        "curve": "False",
    }
    # A table with no unreliable figure carries no note.
    assert "unreliable" not in markdown_text([rows["curve"]])
