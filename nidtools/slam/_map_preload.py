"""Imported by the mapping process's forkserver (:mod:`nidtools.slam.map_process`) before
it forks: what the mapping process needs, and the server's signal handling.

The server ignores SIGTERM (and, as multiprocessing sets it, SIGINT): a scheduler that
signals the whole process group must reach ``nid slam``, which checkpoints and then
stops its mapping process, not kill the server, whose death would take the mapping
process with it (that dies with its parent, ``PR_SET_PDEATHSIG``). The server ends when
``nid slam`` does, as its pipe to it closes.
"""

from __future__ import annotations

import signal

import nidtools.slam.map_server  # noqa: F401  (the mapping process's code, torch with it)

signal.signal(signal.SIGTERM, signal.SIG_IGN)
