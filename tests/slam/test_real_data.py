"""Regression on real frames: ``nid slam`` on the first 60 frames of TUM fr1/rpy (fast
roll, pitch and yaw in a static office), scored by ``nid evaluate`` against the real
motion-capture ground truth. Its bound sits just above what is measured today, so a
change that costs accuracy on real data fails here, not only in a benchmark."""

from __future__ import annotations

import json

import pytest

from tests.helpers.cli import run_nid

pytestmark = pytest.mark.slow

#: ATE RMSE measured when this was written (cm): 1.75 on frames 0-59 (1.77 on all 200).
MEASURED_ATE_CM = 1.75


def test_fr1_rpy_first_60_frames_stay_within_a_tight_ate_bound(capsys, fr1_rpy, tmp_path):
    run = tmp_path / "run"
    code, _, err = run_nid(
        capsys, "preprocess", fr1_rpy, "-o", run, "--end", "60", "--segmenter", "none", "-q"
    )
    assert code == 0, err
    code, _, err = run_nid(capsys, "slam", run / "frames.h5", "-q")
    assert code == 0, err
    code, _, err = run_nid(
        capsys, "evaluate", run / "traj.txt", "--gt", fr1_rpy / "groundtruth.txt", "-o",
        run / "metrics.json",
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads((run / "metrics.json").read_text())
    (traj,) = doc["trajectories"]
    assert traj["poses"]["matched"] == 60
    ate_cm = 100 * traj["ate"]["trans_m"]["rmse"]
    assert ate_cm < 1.25 * MEASURED_ATE_CM, f"ATE {ate_cm:.2f} cm (measured {MEASURED_ATE_CM})"
    # Much better is good news, and a sign the bound no longer guards: set MEASURED_ATE_CM.
    assert ate_cm > 0.5 * MEASURED_ATE_CM, f"ATE {ate_cm:.2f} cm: update MEASURED_ATE_CM"
