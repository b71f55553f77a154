"""``nid evaluate``'s ATE and RPE equal evo's, to 1e-6, on real ground truth.

Estimates are made from the real fr1/rpy and fr3 ground-truth files with noise,
drift, jittered and offset timestamps, dropped poses, and a rigid or scaled change of
world frame; both tools read the same files.
"""

from __future__ import annotations

import numpy as np
import pytest

from nidtools.config import EvaluateConfig
from nidtools.evaluate import evaluate_trajectory
from nidtools.trajectory import read_trajectory
from tests.helpers import synthetic_trajectories as synthetic
from tests.helpers.evo_reference import (
    evo_from_poses,
    evo_metrics,
    max_abs_difference,
    ours_as_evo_dict,
)

TOL = 1e-6

# (ground truth, estimate options, our config, evo options)
CASES = {
    "fr1rpy-se3": (
        ("fr1_rpy", "groundtruth.txt"),
        {"transform_scale": 1.0},
        {},
        {},
    ),
    "fr1rpy-sim3-delta5-all": (
        ("fr1_rpy", "groundtruth.txt"),
        {"transform_scale": 0.37},
        {"align": "sim3", "delta": 5, "pairs": "all"},
        {"align": "sim3", "delta": 5, "all_pairs": True},
    ),
    "fr3xyz-offset-drops-delta10": (
        ("fr3_groundtruth", "fr3_walk_xyz-groundtruth.txt"),
        {"transform_scale": 1.0, "time_offset_s": 0.3, "drop_share": 0.2},
        {"offset_s": -0.3, "delta": 10},
        {"offset": -0.3, "delta": 10},
    ),
    "fr3halfsphere-denser-than-gt-sim3-first100": (
        ("fr3_groundtruth", "fr3_walk_halfsphere-groundtruth.txt"),
        {"transform_scale": 2.0, "rate_hz": 150.0, "jitter_s": 0.002, "drop_share": 0.0},
        {"align": "sim3", "align_first": 100, "max_diff_s": 0.01, "offset_s": 0.004},
        {"align": "sim3", "align_first": 100, "max_diff": 0.01, "offset": 0.004},
    ),
    "fr3sitting-origin-delta3-all": (
        ("fr3_groundtruth", "fr3_sitting_static-groundtruth.txt"),
        {"transform_scale": 1.0},
        {"align": "origin", "delta": 3, "pairs": "all"},
        {"align": "origin", "delta": 3, "all_pairs": True},
    ),
    "fr3rpy-none-unmodelled-offset": (
        ("fr3_groundtruth", "fr3_walk_rpy-groundtruth.txt"),
        {"transform_scale": None, "time_offset_s": 0.012, "jitter_s": 0.009},
        {"align": "none"},
        {"align": "none"},
    ),
    "fr3static-se3-first30": (
        ("fr3_groundtruth", "fr3_walk_static-groundtruth.txt"),
        {"transform_scale": 1.0},
        {"align_first": 30, "delta": 2},
        {"align_first": 30, "delta": 2},
    ),
}


def _estimate(request, tmp_path, gt_spec, est_opts, seed):
    folder = request.getfixturevalue(gt_spec[0])
    gt_path = folder / gt_spec[1]
    gt, _ = read_trajectory(gt_path)
    rng = np.random.default_rng(seed)
    opts = dict(est_opts)
    scale = opts.pop("transform_scale")
    transform = None if scale is None else synthetic.random_sim3(rng, scale)
    est = synthetic.make_estimate(gt, rng, transform=transform, **opts)
    return gt_path, synthetic.write(tmp_path / "est.txt", est)


@pytest.mark.parametrize("case", list(CASES))
def test_equals_evo_on_real_ground_truth(request, tmp_path, case):
    gt_spec, est_opts, ours_cfg, evo_opts = CASES[case]
    gt_path, est_path = _estimate(request, tmp_path, gt_spec, est_opts, seed=len(case))
    est, est_fmt = read_trajectory(est_path)
    gt, gt_fmt = read_trajectory(gt_path)
    result = evaluate_trajectory(est, gt, EvaluateConfig(**ours_cfg), "est", est_fmt, gt_fmt)
    reference = evo_metrics(gt_path, est_path, **evo_opts)
    assert result.matches.matched > 100
    assert max_abs_difference(ours_as_evo_dict(result), reference) < TOL


def test_equals_evo_on_replica_matrices_by_index(replica_office0, tmp_path):
    """The NICE-SLAM convention: Replica 4x4 files, matched by index, SE(3) and Sim(3)."""
    gt_path = replica_office0 / "traj.txt"
    gt, fmt = read_trajectory(gt_path)
    assert fmt == "replica"
    rng = np.random.default_rng(7)
    n = 1500  # fewer than the ground truth: index matching pairs the first 1500
    times = np.arange(n) / 30.0
    noisy = synthetic.perturb(gt.T_world_cam[:n], times, rng)
    est_T = synthetic.apply_sim3(synthetic.random_sim3(rng, 1.5), noisy)
    est_path = synthetic.write_matrix(tmp_path / "est.txt", est_T, rows=3)  # KITTI 3x4
    est, est_fmt = read_trajectory(est_path)
    assert est_fmt == "kitti"
    gt_T = gt.T_world_cam[: len(est)]  # the first poses, as index matching pairs them
    for align in ("se3", "sim3"):
        cfg = EvaluateConfig(align=align, delta=4)
        result = evaluate_trajectory(est, gt, cfg, "est", est_fmt, fmt)
        assert result.matches.mode == "index"
        reference = evo_metrics(
            evo_from_poses(gt_T),
            evo_from_poses(est.T_world_cam),
            max_diff=None,
            align=align,
            delta=4,
        )
        assert max_abs_difference(ours_as_evo_dict(result), reference) < TOL
