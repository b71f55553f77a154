"""The ``nid`` executable for the workflow tests, whose jobs run it as a shell command."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path


def nid_command() -> str:
    """The `nid` of this Python (the workflow's jobs run it as a shell command)."""
    beside = Path(sys.executable).with_name("nid")
    return str(beside) if beside.exists() else shutil.which("nid") or "nid"
