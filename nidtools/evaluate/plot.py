"""The trajectory plot of ``nid evaluate --plot``: a PNG drawn by matplotlib's Agg.

It goes through matplotlib's ``Figure`` API, not ``pyplot``: no display and no global
backend state are involved, so it works headless and inside other programs.

Top: ground truth and each aligned estimate from above, i.e. projected onto the two
axes along which the ground truth spreads most (the world's vertical axis for a
hand-held or wheeled camera, whatever the dataset calls it). Bottom: each
estimate's translational ATE along time (seconds from the earliest pair of all
estimates; the pair index when matched by index).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nidtools.artifacts.base import atomic_output
from nidtools.evaluate.trajectory_metrics import TrajectoryResult

_AXES = "xyz"


def plot_trajectories(results: list[TrajectoryResult], path: Path) -> None:
    """Write the PNG for one or more estimates (all against the same ground truth).

    Raises:
        ArtifactError: the file cannot be written.
    """
    from matplotlib.figure import Figure

    gt_all = np.concatenate([r.positions_gt for r in results])
    spread = np.ptp(gt_all, axis=0)
    a, b = sorted(np.argsort(spread)[1:])  # drop the axis of least spread
    fig = Figure(figsize=(8, 11), layout="constrained")
    top, bottom, rot_ax = fig.subplots(3, 1, height_ratios=[2, 1, 1])
    longest = max(results, key=lambda r: r.matches.matched)
    by_index = any(r.matches.mode == "index" for r in results)
    t0 = min(float(r.times_s[0]) for r in results)
    top.plot(
        longest.positions_gt[:, a], longest.positions_gt[:, b], "k--", lw=1.2, label="ground truth"
    )
    for r in results:
        rmse_cm = 100 * r.ate_trans_m.rmse
        top.plot(
            r.positions_est[:, a],
            r.positions_est[:, b],
            lw=1.0,
            label=f"{r.name} (ATE RMSE {rmse_cm:.2f} cm)",
        )
        x = np.arange(r.matches.matched) if by_index else r.times_s - t0
        bottom.plot(x, 100 * r.ate_errors_m, lw=1.0, label=r.name)
        if r.ate_rot_errors_deg is not None:
            free = " (fit leaves it free)" if r.rotation_degenerate else ""
            rot_ax.plot(x, r.ate_rot_errors_deg, lw=1.0, label=f"{r.name}{free}")
    top.set_xlabel(f"{_AXES[a]} [m]")
    top.set_ylabel(f"{_AXES[b]} [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.set_title(
        f"aligned ({results[0].alignment.mode}) trajectories, seen along {_AXES[3 - a - b]}"
    )
    top.legend(fontsize="small")
    top.grid(True, alpha=0.3)
    bottom.set_xlabel("pair (frame)" if by_index else "time [s]")
    bottom.set_ylabel("translational ATE [cm]")
    bottom.grid(True, alpha=0.3)
    rot_ax.set_xlabel(bottom.get_xlabel())
    rot_ax.set_ylabel("rotational ATE [deg]")
    rot_ax.grid(True, alpha=0.3)
    if any(r.rotation_degenerate for r in results):
        rot_ax.set_title("the alignment leaves the rotation free: see RPE", fontsize="small")
    if len(results) > 1 or any(r.rotation_degenerate for r in results):
        bottom.legend(fontsize="small")
        rot_ax.legend(fontsize="small")
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
