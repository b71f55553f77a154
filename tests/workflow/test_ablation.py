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
    env["JOBS"] = "2"  # two one-thread variants at once on two cores: 132 -> 88-108 s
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
    ate = {name: float(r["ate_cm"]) for name, r in rows.items()}
    acc = {name: float(r["accuracy_cm"]) for name, r in rows.items()}
    # Rendering switches change the map, not the poses: the same ATE to the last digit
    # (tracking aligns depth and colour, never renderings), a worse mesh (13.8 against
    # 6.2 cm accuracy measured).
    assert rows["stratified_sampling"]["ate_cm"] == rows["full"]["ate_cm"]
    assert acc["stratified_sampling"] > 1.5 * acc["full"]
    # Every switch the README says moves the poses moves them (measured, full 0.90 cm:
    # no depth revision 0.73, equidistant keyframes 1.02, no masking 13.8, the paper's
    # neural tracking 18.8) ...
    for name in ("no_depth_revision", "equidistant_keyframes", "no_masking", "neural_tracking"):
        assert abs(ate[name] - ate["full"]) > 0.05 * ate["full"], name
    # ... and the two the method stands on are not small: without masks the people pull
    # the track away, and neural tracking from a constant-velocity guess loses it.
    assert ate["no_masking"] > 5 * ate["full"]
    assert ate["neural_tracking"] > 5 * ate["full"]
    assert ate["full"] < 2.0
    assert (tmp_path / "abl" / "ablation.md").read_text().count("\n") >= len(VARIANTS) + 2
