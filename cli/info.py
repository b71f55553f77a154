"""``nid info FILE``."""

from __future__ import annotations

from pathlib import Path

import click

from cli.common import setup_logging


@click.command()
@click.argument("path", type=click.Path(path_type=Path))
@click.option(
    "--show-config",
    is_flag=True,
    help="Print the resolved config stored in the artifact.",
)
def info(path: Path, show_config: bool) -> None:
    """Summarise an artifact: frames.h5, a trajectory, a mesh."""
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.info import describe, stored_config

    setup_logging(quiet=False)
    lines = stored_config(path).rstrip().splitlines() if show_config else describe(path)
    for line in lines:
        click.echo(line)
