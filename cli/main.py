"""``nid``: the launcher. Known errors become one ``error:`` line and exit code 1."""

from __future__ import annotations

import gc
import signal
import sys
import threading

import click

from nidtools import __version__
from nidtools.errors import Interrupted, NidError, StopNow
from nidtools.threads import prefer_passive_openmp

# Before any command imports torch: idle OpenMP workers sleep rather than spin, so a
# run beside other jobs does not burn their CPU time (nidtools/threads.py).
prefer_passive_openmp()


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, "--version", prog_name="nid")
def nid() -> None:
    """Dense RGB-D SLAM in dynamic scenes with a neural implicit map (NID-SLAM).

    Stages talk through versioned files: preprocess writes frames.h5, slam reads it.
    Run `nid COMMAND --help` for each command's options.
    """


def _register() -> None:
    from .demo import demo
    from .evaluate import evaluate
    from .export import export
    from .extract_mesh import extract_mesh
    from .info import info
    from .preprocess import preprocess
    from .slam import slam
    from .summarize import summarize
    from .synth import synth
    from .view import view

    nid.add_command(preprocess)
    nid.add_command(slam)
    nid.add_command(extract_mesh)
    nid.add_command(export)
    nid.add_command(info)
    nid.add_command(evaluate)
    nid.add_command(summarize)
    nid.add_command(synth)
    nid.add_command(demo)
    nid.add_command(view)


_register()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is, so that every atomic write discards its
    temporary file as on Ctrl-C (``nid slam`` handles it itself: it checkpoints)."""


_terminated = False  # click turns the KeyboardInterrupt into Abort; this remembers why


def _raise_terminated(signum, frame) -> None:
    global _terminated
    _terminated = True
    raise Terminated


def console() -> None:
    """The ``nid`` executable: :func:`main` on the command line, then the process ends.

    The interpreter's last garbage collection is skipped (:func:`gc.freeze` as the process
    ends): with torch loaded it walks every object of every module only to free them
    anyway. From its last output to its end, ``nid slam`` on fr1/xyz's 9 frames took
    0.63-0.78 s, 0.14-0.25 s with it (2026-12-22, x4 alternating; fr1/rpy from 600 0.66 ->
    0.19 s, the synthetic hand-held room 0.81 -> 0.18; git history of the README
    gives the other commands'). Only here, not in :func:`main`, which tests call in their own
    process."""
    try:
        main()
    finally:
        gc.freeze()


MAX_ERROR_CHARS = 1000
"""An error line longer than this is cut in its middle: a message may quote what the user
gave, and that may be a 10 MB string."""


def _line(text: object) -> str:
    """``text`` as one line of at most about :data:`MAX_ERROR_CHARS` characters."""
    line = " ".join(str(text).splitlines())
    if len(line) <= MAX_ERROR_CHARS:
        return line
    head, tail = line[: MAX_ERROR_CHARS - 250], line[-200:]
    return f"{head} ... ({len(line) - len(head) - len(tail)} characters cut) ... {tail}"


def main(argv: list[str] | None = None) -> None:
    """The command line's entry point (``argv``: its arguments, or ``sys.argv``'s); exits
    with 0, 1 (an error: bad input, a usage error such as a missing argument, a fault),
    130 (Ctrl-C) or 143 (SIGTERM)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        nid.main(args=argv, prog_name="nid", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.exceptions.NoArgsIsHelpError as exc:  # `nid` alone: its help
        click.echo(exc.format_message())
        sys.exit(0)
    except click.UsageError as exc:
        # In the project's voice, as every other bad input: one line, exit 1.
        message = exc.format_message().strip().rstrip(".")
        message = message[:1].lower() + message[1:]
        where = exc.ctx.command_path if exc.ctx is not None else "nid"
        click.echo(f"error: {_line(message)} (see `{where} --help`)", err=True)
        sys.exit(1)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Abort as exc:
        if isinstance(exc.__cause__, StopNow):  # click wraps the KeyboardInterrupt
            click.echo(f"interrupted: {exc.__cause__}", err=True)
            sys.exit(exc.__cause__.exit_code)
        click.echo("interrupted; nothing partial was left behind", err=True)
        sys.exit(143 if _terminated else 130)
    except StopNow as exc:
        click.echo(f"interrupted: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt as exc:
        click.echo("interrupted; nothing partial was left behind", err=True)
        sys.exit(143 if isinstance(exc, Terminated) or _terminated else 130)
    except Interrupted as exc:
        click.echo(f"interrupted: {exc}", err=True)
        sys.exit(exc.exit_code)
    except NidError as exc:
        click.echo(f"error: {_line(exc)}", err=True)
        sys.exit(1)
    except MemoryError:  # this process itself (the mapping process reports its own)
        click.echo(
            "error: out of memory: this machine (or the job's memory limit) gives the process "
            "too little; give it more, or less to do (fewer frames, --set slam.map.max_memory_mb)",
            err=True,
        )
        sys.exit(1)
    except OSError as exc:  # what no stage foresaw: a lost mount, a full disk
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"error: {_line(f'{where}{exc.strerror or exc}')}", err=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
