"""Overlap I/O with compute: read items ahead on a background thread."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from typing import TypeVar

from nidtools.threads import helper_pool

T = TypeVar("T")


def prefetch(load: Callable[[int], T], count: int, ahead: int = 3, workers: int = 1) -> Iterator[T]:
    """Yield ``load(0) ... load(count - 1)`` in order, loading up to ``ahead`` items early.

    PNG decoding and undistortion release the GIL, so the network and compression
    of frame i overlap the reading of frame i + 1. Memory stays bounded by
    ``ahead`` items. An exception in ``load`` is raised when its item is reached.
    ``workers`` 0 loads each item when it is reached, on the caller's thread.
    """
    if count <= 0:
        return
    with helper_pool(workers, "nid-prefetch") as pool:
        pending: deque = deque()
        nxt = 0
        try:
            while nxt < count and len(pending) < ahead:
                pending.append(pool.submit(load, nxt))
                nxt += 1
            while pending:
                item = pending.popleft().result()
                if nxt < count:
                    pending.append(pool.submit(load, nxt))
                    nxt += 1
                yield item
        finally:
            for fut in pending:
                fut.cancel()
