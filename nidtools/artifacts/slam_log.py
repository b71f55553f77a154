"""``log.jsonl``: what ``nid slam`` logs, one JSON object per line, and reading it back.

Records (written by :mod:`nidtools.slam.run.pipeline`):

* one per frame, with ``frame`` (its index), ``t_wall_s`` and the frame's figures;
* ``{"resumed_at_frame": N}`` where a resumed call begins (the frames it redoes had
  their older records dropped);
* ``{"run": {...}}`` closing each completed call: frames, seconds, peak memory.

A line cut by a kill is not JSON and is skipped by the readers here.
"""

from __future__ import annotations

import json
from pathlib import Path

from nidtools.artifacts.base import atomic_output
from nidtools.errors import ArtifactError
from nidtools.paths import refuse_special

LOG_FILENAME = "log.jsonl"


def parse_records(text: str) -> list[dict]:
    """The records of a log's text, in order; lines that are not a JSON object skipped."""
    out = []
    for line in text.splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by a kill
        if isinstance(rec, dict):
            out.append(rec)
    return out


def read_records(path: Path) -> list[dict]:
    """:func:`parse_records` of the file (``OSError`` if it cannot be read; ArtifactError
    if it is a FIFO or device, which would block the read)."""
    refuse_special(path, "slam log", ArtifactError)
    return parse_records(Path(path).read_text())


def frame_records(records: list[dict]) -> list[dict]:
    """The per-frame records (those with a ``frame``)."""
    return [r for r in records if "frame" in r]


def last_run(records: list[dict]) -> dict | None:
    """The closing ``run`` record's figures of the log's last call, or None when that call
    did not complete (it was stopped or killed) or wrote none (an older nidtools)."""
    run = records[-1].get("run") if records else None
    return run if isinstance(run, dict) else None


def drop_frames_from(path: Path, start: int) -> None:
    """Before a resume at frame ``start``: drop the records of frames >= ``start`` (they
    are redone) and lines cut by a kill, so the log holds one record per frame;
    rewritten atomically. A missing log is left missing."""
    try:
        records = read_records(path)
    except FileNotFoundError:
        return
    kept = [r for r in records if int(r.get("frame", -1)) < start]
    with atomic_output(Path(path)) as tmp:
        tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
