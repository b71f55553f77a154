"""`nid info` on a slam log: the memory line comes from the last completed call only."""

import json

from nidtools.info import describe_log


def _frame(i: int, t: float) -> dict:
    return {"frame": i, "keyframe": i == 0, "skipped": None, "t_wall_s": t}


def _run(peak: float, mapping: float = 0.0) -> dict:
    return {"run": {"peak_rss_mb": peak, "mapping_peak_rss_mb": mapping}}


def _write(path, records) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def test_the_last_completed_call_gives_the_memory_line(tmp_path):
    log = tmp_path / "log.jsonl"
    _write(log, [_frame(0, 1.0), _frame(1, 2.0), _run(300.0, 500.0)])
    lines = describe_log(log)
    assert "  memory: peak 300 MB (+ 500 MB mapping process) in the last call" in lines
    # A resumed call that completed replaces it.
    _write(
        log,
        [_frame(0, 1.0), _run(300.0), {"resumed_at_frame": 1}, _frame(1, 1.5), _run(420.0)],
    )
    assert "  memory: peak 420 MB in the last call" in describe_log(log)


def test_a_call_that_never_completed_shows_no_memory(tmp_path):
    """An interrupted resumed call writes no run record: the older one is not its."""
    log = tmp_path / "log.jsonl"
    _write(log, [_frame(0, 1.0), _run(300.0), {"resumed_at_frame": 1}, _frame(1, 1.5)])
    lines = describe_log(log)
    assert "resumed at frame 1" in lines[0]
    assert not any("memory" in line for line in lines)
