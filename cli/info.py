"""``nid info FILE``."""

from __future__ import annotations

from pathlib import Path

import click

from .common import InputPath, setup_logging


@click.command()
@click.argument("path", type=InputPath(), required=False)
@click.option(
    "--show-config",
    is_flag=True,
    help="Print the resolved config stored in the artifact.",
)
@click.option(
    "--models",
    is_flag=True,
    help="List the segmentation models nid preprocess finds, and how to add one.",
)
def info(path: Path | None, show_config: bool, models: bool) -> None:
    """Summarise an artifact or result: frames.h5, masks.h5, ckpt.pt, traj.txt, a mesh,
    metrics.json (nid evaluate) or log.jsonl (nid slam); or a run folder: what is in
    it, and the next command it is ready for."""
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.info import describe, stored_config
    from nidtools.preprocess.models import describe_models

    setup_logging(quiet=False)
    if models:
        for line in describe_models():
            click.echo(line)
        if path is None:
            return
    if path is None:
        raise click.UsageError("give an artifact to describe, or --models")
    lines = stored_config(path).rstrip().splitlines() if show_config else describe(path)
    for line in lines:
        click.echo(line)
