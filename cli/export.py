"""``nid export RUN_DIR --format nerfstudio|colmap -o OUT``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.config import resolve_config

from .common import (
    InputPath,
    common_options,
    config_option,
    out_option,
    report,
    threads_option,
    with_logging,
)


@click.command("export")
@click.argument("run_dir", type=InputPath())
@config_option("--format", "fmt", key="export.format", help="The trainer's format.")
@out_option(
    "out_dir", "Folder to write (a new one; --overwrite replaces it).", "RUN_DIR/export-FORMAT"
)
@config_option(
    "--frames", "which", key="export.frames", help="Which tracked frames (lost ones never)."
)
@config_option(
    "--every",
    key="export.every_n",
    type=click.IntRange(min=1),
    help="With --frames every: every N-th.",
)
@config_option(
    "--images",
    key="export.images",
    help="Original images, or inpainting's repairs (slam --save-inpainted; in crowds they "
    "show ghosts: docs/export.md).",
)
@config_option(
    "--points/--no-points",
    key="export.points",
    default=None,
    help="Write points from the frames' static depth (splat initialisation).",
)
@click.option(
    "--frames-file",
    type=InputPath(),
    help="The frames.h5 the run was made from, when it is not where ckpt.pt says.",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing OUT.")
@threads_option("export.threads")
@common_options("export.point_voxel_m=0.01")
@with_logging
def export(
    run_dir: Path, fmt, out_dir, which, every, images, points, frames_file, overwrite,
    threads, configs, overrides, quiet,
) -> None:  # fmt: skip
    """The run's static scene as a training set for Gaussian-splatting and NeRF trainers:
    images, masks of the people to ignore, depth, poses and intrinsics, and points to
    start from (nerfstudio's transforms.json or a COLMAP sparse model)."""
    from nidtools.export import export_run

    config = resolve_config(
        configs,
        {
            "export.format": fmt,
            "export.frames": which,
            "export.every_n": every,
            "export.images": images,
            "export.points": points,
            "export.threads": threads,
        },
        overrides,
    )
    out = out_dir or run_dir / f"export-{config.export.format}"
    summary = export_run(run_dir, out, config, frames_file, overwrite, progress=not quiet)
    report(summary.lines(), quiet)
