"""log.jsonl read back: records, the last call's run record, dropping redone frames."""

from __future__ import annotations

import json

from nidtools.artifacts.slam_log import drop_frames_from, last_run, parse_records

RECORDS = [
    {"frame": 0, "t_wall_s": 1.25, "overlap": 0.1 + 0.2, "map_depth_l1_m": float("nan")},
    {"frame": 1, "t_wall_s": 2.5, "track_loss": None, "skipped": "no valid static depth"},
    {"run": {"frames": 2, "seconds": 2.5}},
    {"resumed_at_frame": 1},
    {"frame": 1, "t_wall_s": 0.75},
    {"frame": 2, "t_wall_s": 1.5},
]


def _write(path, records, tail=""):
    path.write_text("".join(json.dumps(r) + "\n" for r in records) + tail)


def test_parse_skips_lines_cut_by_a_kill_and_non_objects():
    text = '{"frame": 0}\n[1, 2]\n{"frame": 1, "t_wa'
    assert parse_records(text) == [{"frame": 0}]


def test_last_run_is_the_closing_record_of_a_completed_call_only():
    assert last_run(RECORDS[:3]) == {"frames": 2, "seconds": 2.5}
    assert last_run(RECORDS) is None  # the resumed call did not complete
    assert last_run(RECORDS[:2]) is None  # stopped, or an nidtools without run records
    assert last_run([]) is None


def test_drop_frames_from_keeps_earlier_lines_exactly(tmp_path):
    log = tmp_path / "log.jsonl"
    _write(log, RECORDS, tail='{"frame": 3, "t_w')  # a line cut by a kill
    drop_frames_from(log, 1)
    kept = [RECORDS[0], RECORDS[2], RECORDS[3]]  # frame 0, the run and resume records
    assert log.read_text() == "".join(json.dumps(r) + "\n" for r in kept)
    assert not list(tmp_path.glob("*.tmp*"))


def test_drop_frames_from_leaves_a_missing_log_missing(tmp_path):
    drop_frames_from(tmp_path / "log.jsonl", 3)
    assert not (tmp_path / "log.jsonl").exists()
