"""Run ``nid`` in-process; check a failure: exit code 1 and a single ``error: ...`` line."""

from __future__ import annotations

import pytest

from nidtools.cli.main import main


def run_nid(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``nid ARGS`` in-process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, match: str) -> None:
    assert code == 1, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err
    if match not in lines[0]:
        pytest.fail(f"{match!r} not in {lines[0]!r}")
