"""Helpers shared by the benchmarks: run `nid` as a user would, in a fresh process."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
"""The workplace's real data and model (../shared); every bench takes its paths from here."""
SHARED_MODEL = SHARED / "models" / "yolov8n-seg_int8.onnx"
TUM = SHARED / "data" / "tum"
BONN = SHARED / "data" / "bonn"
"""Bonn RGB-D Dynamic segments (TUM layout), e.g. ``rgbd_bonn_crowd_frames206-430``."""
FR1_RPY_200 = TUM / "rgbd_dataset_freiburg1_rpy_first200"


def nid(*args) -> str:
    """Run ``nid ARGS`` in a fresh Python process; exit with its stderr if it fails."""
    res = subprocess.run(
        [sys.executable, "-m", "nidtools.cli.main", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        sys.exit(f"nid {' '.join(map(str, args))} failed:\n{res.stderr}")
    return res.stdout
