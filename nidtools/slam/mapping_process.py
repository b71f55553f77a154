"""The mapping process's start, kept free of heavy imports so it can come first.

A spawned mapping process spends its first seconds importing torch and nidtools (about
4 s on a 2-core machine), and ``nid slam`` spends as long on its own imports before
it could start one. :func:`start_early`, called by the command before those imports,
overlaps the two: the process imports while the command does, then waits for what it
is to map (:class:`~nidtools.slam.map_server.RemoteMap` sends the camera and config as
its first message). Measured on fr1/rpy from 600 (123 frames, ``nid slam -q``, twice
each, one after the other, 2026-12-17): the first frame tracked and mapped 4.3-4.8 ->
2.8-3.0 s after the run's start, the whole command 19.8-20.5 -> 18.2-18.8 s.

This module imports only the standard library.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from multiprocessing.process import BaseProcess
from typing import Any

Started = tuple[BaseProcess, Any, Any]
"""A mapping process and its request and reply queues (``map_server.Started``)."""

_early: Started | None = None


def start_early() -> None:
    """Start a mapping process now, for the next :func:`take` (a second call keeps the
    first one's)."""
    global _early
    if _early is None:
        ctx = mp.get_context("spawn")  # no fork of a process with OpenMP threads
        requests, replies = ctx.Queue(), ctx.Queue()
        process = ctx.Process(target=_main, args=(requests, replies), name="nid-map", daemon=True)
        process.start()
        _early = (process, requests, replies)


def take() -> Started | None:
    """The process :func:`start_early` started (once), or None."""
    global _early
    started, _early = _early, None
    return started


def discard() -> None:
    """Stop a process started early that no run took (a run on one thread, a bad
    argument found after the start)."""
    started = take()
    if started is not None:
        process, requests, _ = started
        requests.put(None)
        process.join(timeout=5.0)
        if process.is_alive():
            process.kill()


def _main(requests: Any, replies: Any) -> None:
    """The spawned process: import the mapping server, then serve as told
    (:func:`nidtools.slam.map_server.serve_when_told`)."""
    # Ctrl-C reaches the whole process group: the parent decides (its own handler).
    # SIGTERM still ends the process here, as multiprocessing's exit handler needs.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from nidtools.slam.map_server import serve_when_told

    serve_when_told(requests, replies)
