"""The pair probe: dense alignment of frame ``i`` to frame ``i - k``, started from the
ground truth's relative pose, over a recording: how far it turns against how far the
camera turned.

    python bench/bench_pairs.py run/bonn/frames.h5                      # k = 10, every 4th frame
    python bench/bench_pairs.py run/bonn/frames.h5 --k 5 10 20 --set photo_gain=true
    python bench/bench_pairs.py run/bonn/frames.h5 --estimate run/bonn/traj.txt  # + errors

A whole run hides a front-end's bias (keyframes, the pose graph and the features correct
it); a pair started at the truth shows it: ``ratio`` is the sum of the estimated
rotations over the sum of the true ones (1: as far as the camera turned; the Bonn crowd's
dense pairs read 1.19 before the exposure gain was fitted, fr1/rpy 1.00). Angles do not
depend on a constant body rotation of the ground truth (a motion-capture marker frame);
the rotation and translation errors do, so they are printed only with ``--estimate``, a
trajectory of the same frames from which that rotation is fitted as ``nid evaluate``
fits it. ``--set KEY=VALUE`` sets ``slam.tracking`` fields (``photo_gain=true``,
``depth_noise=2``, ``photo_weight=0``: point-to-plane only). The frames' dynamic masks
are used as tracking uses them. Nothing is timed.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import yaml

from nidtools.artifacts.frames import FramesReader
from nidtools.config import TrackingConfig
from nidtools.evaluate.matching import match_by_time
from nidtools.evaluate.motion_scale import fit_body_rotation
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.alignment.odometry import AlignConfig, align
from nidtools.slam.alignment.pyramid import build_pyramid
from nidtools.trajectory import read_tum_trajectory


def _angle(R: np.ndarray) -> float:
    return float(rotation_angle_deg(R[None])[0])


def probe(frames: Path, ks: list[int], step: int, tracking: TrackingConfig, estimate: Path | None):
    """Print one row per ``k``: true rotation per pair, the ratio, and (with
    ``estimate``) the mean rotation and translation errors of the aligned pairs."""
    with FramesReader(frames) as reader:
        cam = reader.camera.undistorted() if reader.camera.is_distorted else reader.camera
        T_gt = reader.T_world_cam_gt
        R_cam_body = np.eye(3)
        if estimate is not None:
            est = read_tum_trajectory(estimate)
            m = match_by_time(est.timestamps_s, reader.timestamps_s, 0.02, est_name=str(estimate))
            R_cam_body = fit_body_rotation(T_gt[m.idx_gt], est.T_world_cam[m.idx_est], 10)
        X = np.eye(4)
        X[:3, :3] = R_cam_body
        cfg = AlignConfig.from_tracking(tracking)
        levels, first = tracking.pyramid_levels, tracking.first_level
        cache: dict[int, list] = {}

        def pyramid(i: int) -> list:
            if i not in cache:
                f = reader[i]
                depth = np.where(f.mask, 0, f.depth_m).astype(np.float32)
                cache[i] = build_pyramid(f.color_rgb, depth, cam, levels, first, f.mask)
            return cache[i]

        for k in ks:
            true_deg, est_deg, err_deg, err_cm = [], [], [], []
            for i in range(k, len(reader), step):
                T_true = X.T @ invert_pose(T_gt[i - k]) @ T_gt[i] @ X  # camera frame
                T = align(pyramid(i - k), pyramid(i), T_true, cfg).T_ref_cur
                E = invert_pose(T_true) @ T
                true_deg.append(_angle(T_true[:3, :3]))
                est_deg.append(_angle(T[:3, :3]))
                err_deg.append(_angle(E[:3, :3]))
                err_cm.append(100 * float(np.linalg.norm(E[:3, 3])))
            errors = (
                f"  rotation error {np.mean(err_deg):.2f} deg, translation {np.mean(err_cm):.2f} cm"
                if estimate is not None
                else ""
            )
            print(
                f"k={k:<3} pairs {len(true_deg):>4}  true {np.mean(true_deg):.2f} deg/pair  "
                f"ratio {np.sum(est_deg) / np.sum(true_deg):.3f}{errors}"
            )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("frames", type=Path, help="a frames.h5 with ground truth")
    ap.add_argument("--k", type=int, nargs="+", default=[10], help="frames apart")
    ap.add_argument("--step", type=int, default=4, help="every n-th frame starts a pair")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--estimate", type=Path, help="a trajectory to fit the body rotation from")
    args = ap.parse_args()
    tracking = TrackingConfig()
    for item in args.sets:
        key, value = item.split("=", 1)
        tracking = dataclasses.replace(tracking, **{key: yaml.safe_load(value)})
    probe(args.frames, args.k, args.step, tracking, args.estimate)


if __name__ == "__main__":
    main()
