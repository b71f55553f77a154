"""examples/ablation.sh: the paper's Table 4 with mesh metrics and the paper's tracking."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from nidtools.evaluate.summary import read_csv
from tests.helpers.workflow import nid_command

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "examples" / "ablation.sh"
VARIANTS = [
    "full",
    "no_depth_revision",
    "equidistant_keyframes",
    "stratified_sampling",
    "no_masking",
    "neural_tracking",
]

pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="no bash")


@pytest.mark.slow
def test_each_switch_moves_what_the_readme_says(tmp_path):
    nid = nid_command()
    env = {**os.environ, "PATH": f"{Path(nid).parent}{os.pathsep}{os.environ['PATH']}"}
    # Every stage gets these: one thread (no mapping process to start for 8 frames), one
    # recovery try for a lost frame (the paper's tracking loses most frames of this tiny
    # sequence), a coarse mesh and fewer mesh samples, so the six variants are quick; the
    # switches are what is tested.
    env["SET"] = (
        "slam.threads=1 slam.tracking.lost.hypotheses=1 mesh.voxel_m=0.05 evaluate.samples=20000"
    )
    seq = tmp_path / "seq"
    subprocess.run(
        [nid, "synth", seq, "--config", "synth-walking", "--frames", "8", "--width", "128",
         "--height", "96", "-q"],
        check=True, env=env,
    )  # fmt: skip
    res = subprocess.run(
        ["bash", SCRIPT, seq, tmp_path / "abl", "--masks-dir", "masks"],
        capture_output=True, text=True, env=env,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    rows = {r["sequence"]: r for r in read_csv(tmp_path / "abl" / "ablation.csv")}
    assert sorted(rows) == sorted(VARIANTS)
    assert all(
        float(r["accuracy_cm"]) > 0 and float(r["completion_ratio_pct"]) > 0 for r in rows.values()
    )
    full, strat = rows["full"], rows["stratified_sampling"]
    # Rendering switches change the map, not the poses: same ATE, other mesh.
    assert strat["ate_cm"] == full["ate_cm"]
    assert strat["accuracy_cm"] != full["accuracy_cm"]
    # The paper's tracking (neural steps from a constant-velocity guess) gives other poses.
    assert rows["neural_tracking"]["ate_cm"] != full["ate_cm"]
    assert rows["no_masking"]["ate_cm"] != full["ate_cm"]
    assert (tmp_path / "abl" / "ablation.md").read_text().count("\n") >= len(VARIANTS) + 2
