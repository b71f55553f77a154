"""``nid view RUN_DIR [-o RUN_DIR/view.rrd]``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.config import resolve_config

from .common import InputPath, common_options, report, with_logging


@click.command()
@click.argument("run_dir", type=InputPath())
@click.option(
    "-o",
    "--out",
    "out_path",
    type=click.Path(path_type=Path),
    help="Recording to write.  [default: RUN_DIR/view.rrd, beside any slam.rrd that "
    "`nid slam --record` wrote, which it never replaces]",
)
@click.option(
    "--frames-file",
    type=InputPath(),
    help="frames.h5 of the run, if it is neither in RUN_DIR nor where ckpt.pt says.",
)
@common_options("viz.image_scale=1.0")
@with_logging
def view(run_dir: Path, out_path, frames_file, configs, overrides, quiet) -> None:
    """Build the rerun recording of a finished run (for runs made without
    `nid slam --record`) from its frames.h5, ckpt.pt (or traj.txt), masks.h5,
    inpainted.h5 and mesh.ply; `rerun RUN_DIR/view.rrd` opens it. Needs
    pip install 'nidtools[viz]'."""
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.artifacts.base import check_writable
    from nidtools.viz import require_rerun
    from nidtools.viz.view import build_recording

    require_rerun()
    out_path = out_path or Path(run_dir) / "view.rrd"
    check_writable(out_path)
    config = resolve_config(configs, {}, overrides)
    summary = build_recording(run_dir, out_path, config.viz, frames_file, progress=not quiet)
    report(summary.lines(), quiet)
