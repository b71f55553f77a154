"""``nid summarize RUN_DIR... --csv table.csv --md table.md --plot table.png``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.errors import ConfigError

from .common import InputPath, report, with_logging


@click.command()
@click.argument("run_dirs", nargs=-1, required=True, type=InputPath())
@click.option("--csv", "csv_path", type=click.Path(path_type=Path), help="Write the table as CSV.")
@click.option(
    "--md", "md_path", type=click.Path(path_type=Path), help="Write the table as Markdown."
)
@click.option(
    "--plot", "plot_path", type=click.Path(path_type=Path), help="Write a PNG: ATE and s/frame."
)
@click.option(
    "--variants",
    is_flag=True,
    help="Run folders are SEQUENCE/VARIANT (as the workflow writes them), not one per sequence.",
)
@click.option("--quiet", "-q", is_flag=True, help="Do not print the table.")
@with_logging
def summarize(run_dirs, csv_path, md_path, plot_path, variants: bool, quiet: bool) -> None:
    """One table over many runs: ATE, RPE, mesh metrics and s/frame per sequence (and
    variant), read from each RUN_DIR's metrics.json (nid evaluate) and log.jsonl (nid slam).

    \b
    nid summarize run/*/ --csv run/summary.csv --md run/summary.md
    nid summarize results/fr1_xyz/default results/fr1_xyz/no_masks --variants --plot t.png
    """
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.artifacts.base import check_writable
    from nidtools.evaluate.summary import (
        collect,
        markdown_text,
        plot_summary,
        write_csv,
        write_markdown,
    )

    if len(set(map(str, run_dirs))) != len(run_dirs):
        raise ConfigError("a run folder is given twice")
    for path in (csv_path, md_path, plot_path):
        if path is not None:
            check_writable(path)
    rows = collect(list(run_dirs), variants=variants)
    if csv_path:
        write_csv(rows, csv_path)
    if md_path:
        write_markdown(rows, md_path)
    if plot_path:
        plot_summary(rows, plot_path)
    report(markdown_text(rows).splitlines(), quiet)
