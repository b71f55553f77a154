"""How many CPU threads a ``nid`` process uses, and holding every library to that number.

Each stage takes ``--threads N`` (config ``slam.threads``, ``preprocess.threads``,
``mesh.threads``); 0 means what this process may use: the CPUs of its affinity mask
(``taskset``, SLURM's ``--cpus-per-task``, ``docker --cpuset-cpus``), capped by a cgroup
CPU quota (``docker --cpus``) and by ``OMP_NUM_THREADS`` when set. Never more: a job
given one CPU by ``make -j``, Snakemake or a scheduler uses one.

Why a run collapsed beside other jobs (measured in ``bench/bench_contention.py``):
torch's OpenMP workers, OpenCV's pool and onnxruntime's pool *spin* for a while after
each parallel region, waiting for the next one. Alone, that hides wake-up latency;
beside a busy process, a spinning worker burns the time slice the thread doing real
work needs, and many short parallel regions per frame (mapping is thousands of small
torch ops) turn into a many-fold slowdown. The fixes, each applied here or where the
pool is made:

* threads per library are set once per process to the stage's budget
  (:func:`limit_threads`), so no pool starts more workers than there are CPUs;
* OpenMP workers sleep when idle (``OMP_WAIT_POLICY=PASSIVE``, set by the ``nid``
  launcher before torch loads; :func:`prefer_passive_openmp`), onnxruntime's pool
  does not spin (``session.intra_op.allow_spinning=0``, in ``preprocess/yolo.py``);
* nidtools' own helper threads (reading frames ahead, deflating them, encoding PNGs)
  come from :func:`helper_pool`, and a stage gives them none at one thread: with
  ``--threads 1`` a process runs its work on one thread, helpers inline. With N >= 2
  each stage adds at most its named helpers beside its N-thread pools (``docs/batch-runs.md``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from nidtools.errors import ConfigError

log = logging.getLogger(__name__)

CGROUP_CPU_MAX = Path("/sys/fs/cgroup/cpu.max")


def _cgroup_quota_cpus(path: Path = CGROUP_CPU_MAX) -> int | None:
    """CPUs of a cgroup v2 quota (``"200000 100000"`` -> 2), rounded up; None if unlimited."""
    try:
        quota, period = path.read_text().split()[:2]
    except (OSError, ValueError):
        return None
    if quota == "max":
        return None
    try:
        return max(1, -(-int(quota) // int(period)))
    except (ValueError, ZeroDivisionError):
        return None


def available_cpus() -> int:
    """CPUs this process may use: affinity mask, cgroup quota and ``OMP_NUM_THREADS``."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        n = os.cpu_count() or 1
    quota = _cgroup_quota_cpus()
    if quota is not None:
        n = min(n, quota)
    omp = os.environ.get("OMP_NUM_THREADS", "").split(",")[0].strip()
    if omp.isdigit() and int(omp) > 0:
        n = min(n, int(omp))
    return max(n, 1)


def resolve_threads(requested: int) -> int:
    """The thread count for ``--threads requested`` (0: :func:`available_cpus`).

    Raises:
        ConfigError: a negative count.
    """
    if requested < 0:
        raise ConfigError(f"threads must be 0 (what this process may use) or more, not {requested}")
    available = available_cpus()
    if requested == 0:
        return available
    if requested > available:
        log.warning(
            "%d threads asked for, but this process may use %d CPU(s); the threads will take turns",
            requested,
            available,
        )
    return requested


def prefer_passive_openmp() -> None:
    """Make idle OpenMP workers sleep instead of spin, unless the user chose otherwise.

    Takes effect only if called before the OpenMP runtime loads (before ``import
    torch``); the ``nid`` launcher calls it first thing, and processes it starts
    inherit the environment.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def limit_threads(n: int) -> None:
    """Hold torch, OpenCV and every loaded BLAS/OpenMP pool of this process to ``n`` threads.

    Call it once per process, after the libraries are imported (threadpoolctl sees
    only loaded ones).
    """
    import cv2
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(n)
    try:
        torch.set_num_interop_threads(1)  # nid never forks torch work
    except RuntimeError:
        pass  # already set, or inter-op work already ran in this process
    # OpenCV's own pool busy-waits too; 1 means "run on the calling thread".
    cv2.setNumThreads(n if n > 1 else 0)
    threadpool_limits(limits=n)


class InlineExecutor(Executor):
    """An :class:`~concurrent.futures.Executor` that runs each task at once, in the
    caller: what a helper pool is at one thread."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # raised where the result is read, as a pool would
            future.set_exception(exc)
        return future


def helper_pool(workers: int, name: str) -> Executor:
    """A pool of ``workers`` helper threads named ``name`` (``nid-deflate``...), or, with
    0, an :class:`InlineExecutor` that starts none."""
    if workers <= 0:
        return InlineExecutor()
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix=name)


def helper_threads(threads: int) -> int:
    """Helper threads a stage running ``threads`` threads may add per helper pool: none
    at one thread, one otherwise."""
    return 0 if threads <= 1 else 1
