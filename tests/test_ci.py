"""``.ci/run`` refuses to run without the real data, and the tests then fail, not skip."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_ci_without_shared_beside_the_clone_fails_and_says_why(tmp_path):
    clone = tmp_path / "clone"
    (clone / ".ci").mkdir(parents=True)
    shutil.copy(REPO / ".ci" / "run", clone / ".ci" / "run")
    res = subprocess.run(
        ["bash", str(clone / ".ci" / "run")], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 1
    assert "must lie in ../shared beside the clone" in res.stderr
    assert "../shared/data/tum" in res.stderr and "yolov8n-seg_int8.onnx" in res.stderr


def test_in_ci_a_missing_real_data_file_fails_the_test(tmp_path):
    """The fixtures' skip becomes a failure under NID_REQUIRE_SHARED=1."""
    test = tmp_path / "test_need.py"
    test.write_text(
        "from pathlib import Path\n"
        "import tests.conftest as c\n"
        "def test_it():\n"
        "    c._need(c.SHARED / 'data' / 'nowhere', 'nothing')\n"
    )
    for require, outcome in (("1", "1 failed"), ("0", "1 skipped")):
        res = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", str(test)],
            capture_output=True,
            text=True,
            cwd=REPO,
            env={**os.environ, "NID_REQUIRE_SHARED": require},
            timeout=120,
        )
        assert outcome in res.stdout, res.stdout[-2000:]
        assert "real data not present: nothing, at ../shared/data/nowhere" in res.stdout
