"""How the mapping process starts: forked from a server that has imported torch already.

A mapping process of its own (``slam.threads`` >= 2, :class:`~nidtools.slam.mapping.remote_map.
RemoteMap`) used to be spawned: a fresh interpreter that imported torch (2.5-3.2 s on the
2-core development machine) before it could map the first frame, while tracking waited
for it. Now it is forked from a multiprocessing *forkserver* whose preload
(:mod:`nidtools.slam.mapping._map_preload`) imports it; ``nid slam`` starts that server first
thing (:func:`start_early`), so the import runs on another core while the command does
its own, and the mapping process is ready within milliseconds of being asked for. (Its
optimiser is not torch.optim's, whose first use imports ``torch._dynamo``, 1.3 s more:
:mod:`nidtools.slam.mapping.adam`.)

Why a forkserver, not a plain fork of the tracking process: the server is a process of
one thread that has run no torch operation, so a fork of it inherits no OpenMP pool or
lock held by another thread (the reason spawn was used); the tracking process has both
by the time its system starts.

Where the platform has no forkserver (Windows), the mapping process is spawned as before.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from pathlib import Path
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:  # ForkServerContext does not exist on Windows
    from multiprocessing.context import ForkServerContext, SpawnContext

PRELOAD = ("nidtools.slam.mapping._map_preload",)
"""Modules the server imports before it forks anything."""


def context() -> ForkServerContext | SpawnContext:
    """The multiprocessing context the mapping process starts in (its server running,
    where it is a forkserver: :func:`_start_server`)."""
    if "forkserver" not in mp.get_all_start_methods():
        return cast("SpawnContext", mp.get_context("spawn"))
    ctx = cast("ForkServerContext", mp.get_context("forkserver"))
    ctx.set_forkserver_preload(list(PRELOAD))  # no effect once the server runs
    _start_server()
    return ctx


def _start_server() -> None:
    """Start the forkserver unless it runs, with this process's ``nidtools`` first on its
    path.

    The server is a ``python -c`` process, whose path starts with the working directory,
    and Python 3.11's ignores the path it is given: from a folder holding another
    ``nidtools`` (a checkout of another version), the mapping process ran that code
    beside this one's tracking (seen 2026-12-22). Started with ``PYTHONSAFEPATH`` (no
    working directory) and this package's folder first on ``PYTHONPATH``, for that one
    call: the environment is put back at once."""
    from multiprocessing import forkserver

    root = str(Path(__file__).resolve().parents[2])  # the folder holding nidtools/
    saved = {key: os.environ.get(key) for key in ("PYTHONPATH", "PYTHONSAFEPATH")}
    os.environ["PYTHONSAFEPATH"] = "1"
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (root, saved["PYTHONPATH"]) if p)
    try:
        forkserver.ensure_running()
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def server_pid() -> int | None:
    """The running forkserver's pid, or None (none started, or spawn). CPython keeps it in
    a private attribute of :mod:`multiprocessing.forkserver`; read defensively."""
    from multiprocessing import forkserver

    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    return pid if isinstance(pid, int) else None


def stopped_server() -> int | None:
    """The forkserver's pid when it is stopped (SIGSTOP, SIGTSTP), else None.

    A stopped server cannot fork the mapping process, nor report that it ended: the
    tracking process then waited for it forever, at start or at exit (``nid slam``
    with its forkserver stopped at frame 30 was alive 117 s after its last frame)."""
    pid = server_pid()
    return pid if pid is not None and is_stopped(pid) else None


def is_stopped(pid: int) -> bool:
    """Whether process ``pid`` is stopped (state T or t in /proc; False where unknown)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    state = stat.rpartition(")")[2].split()[:1]
    return bool(state) and state[0] in ("T", "t")


def end_server() -> None:
    """Kill the forkserver (the next mapping process starts a new one)."""
    pid = server_pid()
    if pid is not None:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def start_early(threads: int | None = None) -> None:
    """Start the server now, so that its imports overlap the caller's: call it while the
    process is still light (``nid slam`` before it imports torch).

    ``threads``: the ``--threads`` given (None or 0: what this process may use); with one,
    mapping runs in the caller and no server starts. A server that no mapping process
    follows (a config file's ``slam.threads: 1``) costs a background import, no more.
    """
    from nidtools.threads import available_cpus

    if (threads or available_cpus()) < 2:
        return
    context()  # a forkserver starts there
