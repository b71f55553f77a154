"""``log.jsonl``: what ``nid slam`` logs, one JSON object per line, and reading it back.

Records (written by :mod:`nidtools.slam.pipeline`):

* one per frame, with ``frame`` (its index), ``t_wall_s`` and the frame's figures;
* ``{"resumed_at_frame": N}`` where a resumed call begins (the frames it redoes had
  their older records dropped);
* ``{"run": {...}}`` closing each completed call: frames, seconds, peak memory.

A line cut by a kill is not JSON and is skipped by the readers here.
"""

from __future__ import annotations

import json
from pathlib import Path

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
    """:func:`parse_records` of the file (``OSError`` if it cannot be read)."""
    return parse_records(Path(path).read_text())


def frame_records(records: list[dict]) -> list[dict]:
    """The per-frame records (those with a ``frame``)."""
    return [r for r in records if "frame" in r]
