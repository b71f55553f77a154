"""How the mapping process starts: forked from a server that has imported torch already.

A mapping process of its own (``slam.threads`` >= 2, :class:`~nidtools.slam.map_server.
RemoteMap`) used to be spawned: a fresh interpreter that imported torch (2.5-3.2 s on the
2-core development machine) before it could map the first frame, while tracking waited
for it. Now it is forked from a multiprocessing *forkserver* whose preload
(:mod:`nidtools.slam._map_preload`) imports it; ``nid slam`` starts that server first
thing (:func:`start_early`), so the import runs on another core while the command does
its own, and the mapping process is ready within milliseconds of being asked for. (Its
optimiser is not torch.optim's, whose first use imports ``torch._dynamo``, 1.3 s more:
:mod:`nidtools.slam.adam`.)

Why a forkserver, not a plain fork of the tracking process: the server is a process of
one thread that has run no torch operation, so a fork of it inherits no OpenMP pool or
lock held by another thread (the reason spawn was used); the tracking process has both
by the time its system starts.

Where the platform has no forkserver (Windows), the mapping process is spawned as before.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:  # ForkServerContext does not exist on Windows
    from multiprocessing.context import ForkServerContext, SpawnContext

PRELOAD = ("nidtools.slam._map_preload",)
"""Modules the server imports before it forks anything."""


def context() -> ForkServerContext | SpawnContext:
    """The multiprocessing context the mapping process starts in."""
    if "forkserver" not in mp.get_all_start_methods():
        return cast("SpawnContext", mp.get_context("spawn"))
    ctx = cast("ForkServerContext", mp.get_context("forkserver"))
    ctx.set_forkserver_preload(list(PRELOAD))  # no effect once the server runs
    return ctx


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
    if context().get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()
