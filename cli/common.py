"""Options and reporting shared by every ``nid`` command."""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from pathlib import Path

import click

config_option = click.option(
    "--config",
    "configs",
    multiple=True,
    metavar="FILE|PRESET",
    help="YAML config file or preset name (tum, bonn, replica); repeatable, later ones win.",
)
set_option = click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override one config value, e.g. --set preprocess.refine.radius_px=7; repeatable.",
)
quiet_option = click.option("--quiet", "-q", is_flag=True, help="No progress bar or summary.")


def threads_option(key: str) -> Callable:
    """``--threads N``, stored as config ``key`` (0: what this process may use)."""
    return click.option(
        "--threads",
        type=click.IntRange(min=0),
        metavar="N",
        help=f"CPU threads ({key}) [0: the CPUs this process may use, from its affinity, "
        "cgroup quota and OMP_NUM_THREADS]. Give each of several parallel jobs its share.",
    )


def out_option(dest: str, help: str) -> Callable:
    """The required ``-o/--out PATH`` of a command that writes an artifact."""
    return click.option(
        "-o", "--out", dest, required=True, type=click.Path(path_type=Path), help=help
    )


def common_options(fn: Callable) -> Callable:
    """``--config``, ``--set`` and ``--quiet``, in that order in ``--help``."""
    return config_option(set_option(quiet_option(fn)))


class _LineFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        prefix = "warning: " if record.levelno >= logging.WARNING else ""
        return prefix + record.getMessage()


def setup_logging(quiet: bool) -> None:
    """Warnings always reach stderr as one line each; info only without ``--quiet``."""
    log = logging.getLogger("nidtools")
    log.handlers.clear()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LineFormatter())
    log.addHandler(handler)
    log.setLevel(logging.WARNING if quiet else logging.INFO)
    log.propagate = False


def with_logging(fn: Callable) -> Callable:
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        setup_logging(kwargs.get("quiet", False))
        return fn(*args, **kwargs)

    return wrapper


def report(lines: list[str], quiet: bool) -> None:
    if not quiet:
        for line in lines:
            click.echo(line)
