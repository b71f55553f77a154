"""The prose stays where a newcomer finds it: a README of a few screens whose links all
lead somewhere, config docstrings that state a rule and its figure (measurements live in
``docs/decisions``), and a results table generated from a bench's result file."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README_MAX_LINES = 400
DOCSTRING_MAX_LINES = 15


def test_the_readme_fits_on_a_few_screens():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"


def test_the_readme_says_early_how_to_get_a_model_and_bring_a_camera():
    # A user with a recording of their own reads the first screens only.
    first = "\n".join((REPO / "README.md").read_text().splitlines()[:80])
    for needed in ("yolo export model=", "quantize_dynamic", "--model", "intrinsics.yaml"):
        assert needed in first, f"the README's first 80 lines do not say {needed!r}"


def test_every_local_link_of_the_readme_and_docs_leads_to_a_file():
    pages = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(REPO)} -> {target}")
    assert not broken, broken


def test_no_config_docstring_is_a_measurement_diary():
    """Broken by putting a decision's figures back into a field's docstring (the
    front-end's ran to 20 lines, the motion masks' to 21)."""
    long = [
        (path.name, node.lineno, node.end_lineno - node.lineno + 1)
        for path in sorted((REPO / "nidtools" / "config").glob("*.py"))
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Expr)
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
        and node.end_lineno - node.lineno + 1 > DOCSTRING_MAX_LINES
    ]
    assert not long, f"docstrings over {DOCSTRING_MAX_LINES} lines at (file, line, length): {long}"


def test_the_results_table_is_made_from_a_result_file(tmp_path):
    from bench.results_table import newest, table

    row = {
        "name": "bonn_crowd_frames206-430",
        "nid": {"frames": 225, "ate_cm": 2.0, "s_per_frame": 0.25},
        "open3d": {"ate_cm": 40.0, "s_per_frame": 0.5},
    }
    alone = {"name": "synth-loop", "nid": {"frames": 600, "ate_cm": 0.32, "s_per_frame": 0.1},
             "open3d": None}  # fmt: skip
    record = {"started_utc": "2026-12-25 08:17 UTC", "commit": "abc", "dirty": True,
              "rows": [row, alone]}  # fmt: skip
    (tmp_path / "baselines-20261224T0000Z.json").write_text(json.dumps({**record, "rows": []}))
    (tmp_path / "baselines-20261225T0817Z.json").write_text(json.dumps(record))
    partial = {**record, "only": ["fr1_xyz"]}  # a recheck of one row: no results table
    (tmp_path / "baselines-20261225T0833Z.json").write_text(json.dumps(partial))
    path = newest(tmp_path)
    assert path is not None and path.name == "baselines-20261225T0817Z.json"
    lines = table(json.loads(path.read_text())).splitlines()
    assert lines[2] == (
        "| bonn_crowd_frames206-430 | 225 | 2.00 | 40.00 | 0.05 | 0.50 | 2026-12-25 | abc+ |"
    )
    assert lines[3] == "| synth-loop | 600 | 0.32 | - | - | - | 2026-12-25 | abc+ |"
