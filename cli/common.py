"""Options and reporting shared by every ``nid`` command."""

from __future__ import annotations

import functools
import logging
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import click

from nidtools.config import field_info, preset_names, preset_values
from nidtools.paths import special_kind

configs_option = click.option(
    "--config",
    "configs",
    multiple=True,
    metavar="FILE|PRESET",
    help=f"YAML config file or preset name ({', '.join(preset_names())}); repeatable, later "
    "ones win.",
)
quiet_option = click.option("--quiet", "-q", is_flag=True, help="No progress bar or summary.")


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    return "none" if value is None else str(value)


class _ConfigOption(click.Option):
    """A click option bound to config ``config_key``: its ``[default: ...]`` is the
    dataclass default (or ``shown``) and what the shipped presets set, read only when
    ``--help`` is drawn (the presets are files: no command pays for them otherwise)."""

    def __init__(self, *args, config_key: str, default_text: str, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.config_key = config_key
        self.default_text = default_text

    def get_help_extra(self, ctx: click.Context) -> dict:
        extra = dict(super().get_help_extra(ctx))
        text = self.default_text
        by_preset = preset_values(self.config_key)
        if by_preset:
            text += "; " + ", ".join(f"{n} preset: {_shown(v)}" for n, v in by_preset.items())
        extra["default"] = text
        return extra  # type: ignore[return-value]


def config_option(*decls: str, key: str, help: str, shown: str | None = None, **kwargs) -> Callable:
    """An option whose value becomes config ``key`` (the command maps it; ``None`` when
    not given, so presets and files decide). Its choices (a ``Literal``) and the default
    ``--help`` shows come from the config dataclasses and the shipped presets: one
    source, so a new value or default cannot drift between config and CLI."""
    tp, default = field_info(key)
    if typing.get_origin(tp) is Literal and "type" not in kwargs:
        kwargs["type"] = click.Choice(typing.get_args(tp))
    text = shown if shown is not None else _shown(default)
    return click.option(
        *decls, cls=_ConfigOption, help=help, config_key=key, default_text=text, **kwargs
    )


def set_option(example: str) -> Callable:
    """``--set KEY=VALUE``, its example a key of the command's own section."""
    return click.option(
        "--set",
        "overrides",
        multiple=True,
        metavar="KEY=VALUE",
        help=f"Override one config value, e.g. --set {example}; repeatable.",
    )


def threads_option(*keys: str) -> Callable:
    """``--threads N``, stored as config ``keys`` (0: what this process may use)."""
    return config_option(
        "--threads",
        key=keys[0],
        type=click.IntRange(min=0),
        metavar="N",
        help=f"CPU threads ({', '.join(keys)}); 0: the CPUs this process may use, from its "
        "affinity, cgroup quota and OMP_NUM_THREADS. Give each of several parallel jobs its "
        "share.",
    )


class InputPath(click.Path):
    """A path the command reads (``pathlib.Path``): one that is a FIFO, a socket or a
    device is refused at once, since reading it would block (``nid evaluate FIFO`` hung
    until it was killed)."""

    def __init__(self) -> None:
        super().__init__(path_type=Path)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        path = super().convert(value, param, ctx)
        kind = special_kind(path)
        if kind is not None:
            self.fail(f"{path} is {kind}, not a regular file or folder", param, ctx)
        return path


def out_option(dest: str, help: str, default: str) -> Callable:
    """``-o/--out PATH`` of a command that writes an artifact; without it the command
    writes where ``default`` (shown in ``--help``) says."""
    return click.option(
        "-o",
        "--out",
        dest,
        type=click.Path(path_type=Path),
        help=f"{help}  [default: {default}]",
    )


def common_options(set_example: str) -> Callable:
    """``--config``, ``--set`` (its example ``set_example``) and ``--quiet``, in that
    order in ``--help``."""

    def decorate(fn: Callable) -> Callable:
        return configs_option(set_option(set_example)(quiet_option(fn)))

    return decorate


class _LineFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        prefix = "warning: " if record.levelno >= logging.WARNING else ""
        message = record.getMessage()
        if record.name == "py.warnings":
            # "path:line: Category: text\n  source line" -> "Category: text"
            message = message.strip().splitlines()[0].split(": ", 1)[-1]
        return prefix + message


def setup_logging(quiet: bool) -> None:
    """Warnings always reach stderr as one line each, ``warning: ...`` (ours and those
    of libraries, through Python's warnings module); info only without ``--quiet``."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LineFormatter())
    for name, level in (("nidtools", logging.WARNING if quiet else logging.INFO),
                        ("py.warnings", logging.WARNING)):  # fmt: skip
        log = logging.getLogger(name)
        log.handlers.clear()
        log.addHandler(handler)
        log.setLevel(level)
        log.propagate = False
    logging.captureWarnings(True)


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
