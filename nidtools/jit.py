"""Compiled loops: numba's ``njit`` as nidtools uses it.

Some per-pixel and per-point work reads each element once but takes numpy dozens of
whole-array passes and temporaries: a Gauss-Newton step's residuals, Jacobians and
normal equations, a z-buffer, a depth pyramid's levels and normals. Those run as one
compiled loop each (issue 25: tracking at a 30 Hz camera's rate on one core).

How they are compiled, and why:

* ``cache=True``: the machine code is kept beside the module (or in numba's per-user
  cache when that folder is read-only), so a machine compiles each loop once (a few
  seconds in all, on the first run) and later processes load it.
* ``nogil=True``: the frame loaders' threads go on while a loop runs.
* No ``parallel``: one thread, so ``--threads`` keeps its meaning.
* No ``fastmath``: IEEE arithmetic in a fixed order, so a run reproduces bit for bit.
* ``error_model="numpy"``: a division by zero gives inf/nan as numpy's would, rather
  than raising (every loop guards its divisions; this only drops the checks).

A process's first compiled loop also pays numba's own start-up, once: its code
generator's registries and, with them, scipy's BLAS (0.4-0.6 s on the 2-core
development machine, against about 10 ms to load one loop's cached code).
:func:`start_up` pays it where nothing waits for it: the mapping process's forkserver
pays it beside the tracking process's imports (:mod:`nidtools.slam.mapping._map_preload`), and
the tracking process pays its own while the first frame's map is built
(:meth:`SlamSystem._start_map <nidtools.slam.system.SlamSystem._start_map>`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable)


def njit(fn: F) -> F:
    """``fn`` compiled as described in the module docstring."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)  # type: ignore[return-value]


@njit
def _identity(x: int) -> int:
    return x


def start_up() -> None:
    """Pay numba's one-off start-up now (see the module docstring): load one trivial
    loop's cached code, which loads what every later loop's needs. (scipy's OpenBLAS
    starts its idle thread pool, as numpy's does on import: both stop it before a fork.)"""
    _identity(0)
