"""Imported by the mapping process's forkserver (:mod:`nidtools.slam.mapping.map_process`) before
it forks: what the mapping process needs, and the server's signal handling and exit.

The server ignores SIGTERM (and, as multiprocessing sets it, SIGINT): a scheduler that
signals the whole process group must reach ``nid slam``, which checkpoints and then
stops its mapping process, not kill the server, whose death would take the mapping
process with it (that dies with its parent, ``PR_SET_PDEATHSIG``). The server ends when
``nid slam`` does, as its pipe to it closes.
"""

from __future__ import annotations

import atexit
import gc
import signal

import nidtools.slam.mapping.map_server
import nidtools.slam.mapping.remote_map  # noqa: F401  (its serve loop)
from nidtools.jit import start_up

signal.signal(signal.SIGTERM, signal.SIG_IGN)
# numba's start-up (nidtools.jit), or the first round pays it: its keyframe's sampling
# weights are the mapping process's first compiled loop. fr1/xyz: the first round
# 1.33 -> 0.91-1.07 s; the tracking process may then wait up to 0.35 s more for the
# server, which was ready before it (paid after the fork instead, the child is ready
# 0.6 s later, and the first round starts later by about 0.15 s than this way).
start_up()
# The server outlives ``nid slam`` by its own exit, and holds the same stdout and stderr:
# a caller that reads them through a pipe (the benches, a workflow's log, ``$(...)``)
# waits for it too. Its last garbage collection is skipped, as ``nid``'s own is
# (``cli/main.py``, ``console``): that caller got its end of file 0.7-0.8 s after ``nid
# slam`` exited, now 0.2 s (fr1/xyz, 2026-12-22).
atexit.register(gc.freeze)
