"""The table over many runs: numbers copied from metrics.json, time from log.jsonl."""

from __future__ import annotations

import json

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
