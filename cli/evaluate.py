"""``nid evaluate EST... --gt GT`` and ``nid evaluate --mesh M --gt-mesh G``."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from nidtools.config import resolve_config
from nidtools.errors import EvaluationError

from .common import InputPath, common_options, config_option, report, with_logging

_path = click.Path(path_type=Path)
_input = InputPath()
log = logging.getLogger(__name__)


@click.command()
@click.argument("estimates", nargs=-1, type=_input)
@click.option(
    "--gt",
    type=_input,
    help="Ground truth of the estimates: a trajectory file (TUM, KITTI, Replica), a frames.h5 "
    "(the ground truth it carries) or a run folder (its groundtruth.txt).",
)
@click.option("-o", "--out", "out_json", type=_path, help="Write the metrics as JSON here.")
@click.option(
    "--plot", "plot_png", type=_path, help="Write a PNG: trajectories from above, error in time."
)
@config_option(
    "--format",
    "fmt",
    key="evaluate.format",
    help="Trajectory format: TUM lines, KITTI 3x4 or Replica 4x4 per line.",
)
@config_option(
    "--match",
    key="evaluate.match",
    help="Pair poses by nearest timestamp or by index (NICE-SLAM); auto: time for TUM "
    "files, index for matrix files.",
)
@config_option("--max-diff", key="evaluate.max_diff_s", type=float, help="Timestamp tolerance, s.")
@config_option(
    "--offset", key="evaluate.offset_s", type=float, help="Added to the estimate's timestamps, s."
)
@config_option("--align", key="evaluate.align", help="Alignment before the errors.")
@config_option(
    "--align-first",
    key="evaluate.align_first",
    type=int,
    shown="all",
    help="Fit the alignment on the first N pairs only.",
)
@config_option("--delta", key="evaluate.delta", type=float, help="RPE step.")
@config_option(
    "--delta-unit",
    key="evaluate.delta_unit",
    help="RPE step in frames or seconds (--delta 1 --delta-unit s: RPE per second).",
)
@config_option(
    "--pairs",
    key="evaluate.pairs",
    help="RPE pairs; auto: consecutive for f, all for s.",
)
@click.option("--mesh", type=_input, help="Reconstructed mesh.")
@click.option("--gt-mesh", type=_input, help="Ground-truth mesh (same world frame).")
@click.option("--gt-traj", type=_input, help="Ground-truth camera poses, for culling and Depth L1.")
@click.option(
    "--frames-file",
    "frames",
    type=_input,
    help="frames.h5 whose intrinsics culling and Depth L1 use.",
)
@click.option(
    "--frames",
    "frames_old",
    type=_input,
    hidden=True,
    help="Old name of --frames-file (--frames is a count in synth and demo).",
)
@config_option("--samples", key="evaluate.samples", type=int, help="Surface samples per mesh.")
@config_option("--seed", key="evaluate.seed", type=int, help="Seed of the surface sampling.")
@config_option(
    "--cull/--no-cull",
    key="evaluate.cull",
    default=None,
    help="Cull the mesh to the ground-truth frusta when --gt-traj is given.",
)
@config_option(
    "--depth-l1",
    "depth_l1_views",
    key="evaluate.depth_l1_views",
    type=int,
    help="Depth L1 over this many ground-truth views (0: off).",
)
@common_options("evaluate.max_diff_s=0.03")
@with_logging
def evaluate(
    estimates,
    gt,
    out_json,
    plot_png,
    fmt,
    match,
    max_diff,
    offset,
    align,
    align_first,
    delta,
    delta_unit,
    pairs,
    mesh,
    gt_mesh,
    gt_traj,
    frames,
    frames_old,
    samples,
    seed,
    cull,
    depth_l1_views,
    configs,
    overrides,
    quiet,
) -> None:
    """Trajectory metrics (ATE, RPE) of ESTIMATES against --gt, one row each, and
    reconstruction metrics (accuracy, completion, completion ratio, Depth L1) of --mesh
    against --gt-mesh, computed as evo and NICE-SLAM's eval_recon.py do.

    Every convention is a flag and a config key (evaluate.*), and is written into the
    JSON next to the numbers.
    """
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.artifacts.base import check_writable
    from nidtools.evaluate import run_evaluate

    flags = {
        "evaluate.format": fmt,
        "evaluate.match": match,
        "evaluate.max_diff_s": max_diff,
        "evaluate.offset_s": offset,
        "evaluate.align": align,
        "evaluate.align_first": align_first,
        "evaluate.delta": delta,
        "evaluate.delta_unit": delta_unit,
        "evaluate.pairs": pairs,
        "evaluate.samples": samples,
        "evaluate.seed": seed,
        "evaluate.cull": cull,
        "evaluate.depth_l1_views": depth_l1_views,
    }
    config = resolve_config(configs, flags, overrides)
    if frames_old is not None:
        if frames is not None:
            raise click.UsageError("give --frames-file only (--frames is its old name)")
        log.warning("--frames is now --frames-file (--frames is a count in synth and demo)")
        frames = frames_old
    if plot_png is not None and not estimates:
        raise EvaluationError("--plot draws trajectories: give estimated trajectories and --gt")
    for path in (out_json, plot_png):
        if path is not None:
            check_writable(path)  # before the work, not after
    result = run_evaluate(config, estimates, gt, mesh, gt_mesh, gt_traj, frames)
    lines = result.lines()
    if out_json is not None:
        result.write_json(out_json)
        lines.append(f"wrote {out_json}")
    if plot_png is not None:
        result.plot(plot_png)
        lines.append(f"wrote {plot_png}")
    report(lines, quiet)
