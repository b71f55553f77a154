"""The mapping process: :class:`RemoteMap` runs a
:class:`~nidtools.slam.mapping.map_server.MapServer` in a process of its own beside
tracking (forked from the server of
:mod:`~nidtools.slam.mapping.map_process`), fed through queues; the process's own set-up
(:func:`keep_freed_memory`, dying with its parent, :func:`warm_up`), the serve loop and
how a failure of that process is told (:class:`~nidtools.slam.mapping.map_server.MappingError`:
killed, stopped, out of memory, a reply lost). Why a process and not a thread, and what
the requests are: :mod:`nidtools.slam.mapping.map_server`.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import multiprocessing as mp
import multiprocessing.connection
import os
import queue
import resource  # imported up front: at the end, memory may have run out
import signal
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nidtools import jit
from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.slam.mapping import map_process
from nidtools.slam.mapping.adam import FusedAdam
from nidtools.slam.mapping.map_server import (
    MappingError,
    MapServer,
    Progress,
    Reply,
    RoundRequest,
    RoundResult,
)
from nidtools.slam.mapping.maps import SceneMap
from nidtools.threads import limit_threads

log = logging.getLogger(__name__)


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to keep freed memory for reuse rather than give big blocks
    back to the system; True if it could.

    A mapping step allocates and frees tens of MB of temporaries and gradients. By
    default glibc serves blocks over a size threshold with fresh ``mmap`` pages and
    unmaps them on free, so every step page-faults its memory in again: about 10% of
    a step here (96 against 87 ms on TUM fr1's map at one thread), for some 20-30 MB
    more peak memory. No-op where there is no glibc.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
        return bool(libc.mallopt(M_MMAP_THRESHOLD, 1 << 30)) and bool(
            libc.mallopt(M_TRIM_THRESHOLD, 1 << 30)
        )
    except (OSError, AttributeError):
        return False


def _die_with_parent() -> None:
    """End this process at once when ``nid slam``'s process dies, so a killed run leaves
    no mapping process behind.

    A thread waits on the parent's sentinel (a pipe that closes when it dies) and kills
    this process then: it may be blocked where the serve loop never looks again (reading
    a request the parent died while sending; the queues' pipes stay open here, so no
    end of file comes). Linux's ``PR_SET_PDEATHSIG`` is set too, but it follows the
    process that forked this one: the forkserver (:mod:`~nidtools.slam.mapping.map_process`),
    which itself lives as long as this process does.
    """
    try:
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    parent = mp.parent_process()
    if parent is not None:

        def watch(sentinel: int) -> None:
            mp.connection.wait([sentinel])
            os.kill(os.getpid(), signal.SIGKILL)

        threading.Thread(target=watch, args=(parent.sentinel,), daemon=True).start()


def warm_up() -> None:
    """Pay torch's one-off costs before the first frame needs them: the first backward
    pass and optimiser step initialise their kernels; and numba's start-up where the
    forkserver has not paid it already (a spawned process:
    :mod:`~nidtools.slam.mapping.map_process`)."""
    p = torch.nn.Parameter(torch.zeros(8, 8))
    opt = FusedAdam([{"params": [p], "lr": 1e-3}])
    (p * 2).sum().backward()
    opt.step()
    jit.start_up()


STOPPED_GRACE_S = 5.0
"""A mapping process stopped (SIGSTOP) this long while tracking waits for it is a failure."""
STOP_GRACE_S = 10.0
"""After SIGINT/SIGTERM, tracking waits this long for a reply before it gives up on it."""


def _proc_status(pid: int) -> dict[str, str]:
    """``/proc/PID/status`` as a dict (empty where there is no procfs or no process)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return {}
    return dict(line.split(":\t", 1) for line in text.splitlines() if ":\t" in line)


def _register_again(*queues: Any) -> None:
    """Tell the resource tracker (again) of the queues' semaphores before they are
    unlinked. One killed mid-run is relaunched empty, and each unlink then printed
    the new tracker's traceback (``KeyError: '/mp-...'``, six of them); registering
    a name twice is harmless, a set keeps it once."""
    from multiprocessing import resource_tracker

    for q in queues:
        for lock in (
            getattr(q, "_rlock", None),
            getattr(q, "_wlock", None),
            getattr(q, "_sem", None),
        ):
            name = getattr(getattr(lock, "_semlock", None), "name", None)
            if isinstance(name, str):
                try:
                    resource_tracker.register(name, "semaphore")
                except (OSError, ValueError):  # no tracker to tell: nothing to tidy either
                    pass


def _continue_tracker() -> None:
    """Continue the resource tracker if it is stopped: it ends when this process does
    (its pipe closes), tidying what it tracks, only if it runs; a stopped one was left
    behind as an orphan."""
    from multiprocessing import resource_tracker

    pid = getattr(getattr(resource_tracker, "_resource_tracker", None), "_pid", None)
    if isinstance(pid, int) and map_process.is_stopped(pid):
        log.warning("the resource tracker (pid %d) was stopped; it was continued", pid)
        try:
            os.kill(pid, signal.SIGCONT)
        except OSError:
            pass


def _server_stopped(pid: int) -> str:
    """Why the run fails; the caller says what was kept and how to go on."""
    return (
        f"the mapping process's forkserver (pid {pid}) is stopped (SIGSTOP or SIGTSTP), "
        f"so the run could not end; continue it (kill -CONT {pid}) or end it"
    )


def _describe_exit(exitcode: int | None, peak_mb: float) -> str:
    """Why a mapping process ended, in words, with the memory it was last seen at."""
    at = (
        f" at {peak_mb / 1024:.1f} GB of memory"
        if peak_mb >= 1024
        else (f" at {peak_mb:.0f} MB of memory" if peak_mb > 0 else "")
    )
    if exitcode is not None and exitcode < 0:
        name = signal.Signals(-exitcode).name if -exitcode in signal.valid_signals() else exitcode
        if exitcode == -signal.SIGKILL:
            return (
                f"the mapping process was killed (SIGKILL){at}: the kernel's out-of-memory "
                "killer ends processes this way when memory runs out"
            )
        return f"the mapping process was killed by {name}{at}"
    return f"the mapping process exited unexpectedly (exit code {exitcode}){at}"


_REQUESTS: dict[str, Callable[..., Any]] = {
    "create": MapServer.create,
    "add_keyframe": MapServer.add_keyframe,
    "round": MapServer.round,
    "grow": MapServer.grow,
    "state": MapServer.state,
    "load": MapServer.load,
}
"""The requests the mapping process serves (the names are the wire format of
:class:`RemoteMap`'s typed methods, nothing else)."""


def _report_progress(replies: mp.Queue, seq: int, done: int, total: int) -> None:
    replies.put(("progress", seq, done, total))


class _TestFault:
    """The tests' hook into the mapping process (``NID_TEST_MAP_FAULT``): ``memory:N``
    raises a real :class:`MemoryError` in the N-th mapping round, ``drop:N`` sends no
    reply to the N-th request and goes on. Unset (every user's run) it does nothing."""

    ENV = "NID_TEST_MAP_FAULT"

    def __init__(self, kind: str = "", n: int = 0):
        self.kind, self.n = kind, n

    @classmethod
    def from_env(cls) -> _TestFault:
        spec = os.environ.get(cls.ENV, "")
        kind, _, n = spec.partition(":")
        if kind not in ("memory", "drop") or not n.isdigit():
            return cls()
        return cls(kind, int(n))

    def strike(self, seq: int, round_number: int) -> None:
        if self.kind == "memory" and round_number == self.n:
            raise MemoryError(f"test hook {self.ENV}=memory:{self.n}")

    def drops(self, seq: int) -> bool:
        return self.kind == "drop" and seq == self.n


def _serve(
    requests: mp.Queue,
    replies: mp.Queue,
    camera: dict,
    cfg: SlamConfig,
    threads: int,
    deterministic: bool = False,
):
    """The mapping process: answer requests in order until ``None`` arrives, or until
    the parent is gone (killed: it never sends ``None``). Every reply carries its
    request's number, so a reply that could not be sent is noticed, not waited for."""
    # The parent decides when to stop (it checkpoints first), also when a scheduler
    # signals the whole process group; it dies with the parent (SIGKILL) in any case.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent()
    keep_freed_memory()
    limit_threads(threads)
    if deterministic:  # as the caller's (``nid slam --deterministic``)
        torch.use_deterministic_algorithms(True, warn_only=True)
    broken: list[str] = []

    def feeder_failed(exc: BaseException, obj: Any) -> None:
        # The queue's feeder thread could not send a reply (out of memory for its
        # buffer, say): say so in a small message and stop serving.
        broken.append(f"{type(exc).__name__}: {exc}")
        seq = obj[1] if isinstance(obj, tuple) and len(obj) > 1 else -1
        replies.put(("lost", seq, broken[-1]))

    replies._on_queue_feeder_error = feeder_failed  # type: ignore[attr-defined]
    server = MapServer(PinholeCamera.from_dict(camera), cfg)
    fault = _TestFault.from_env()
    rounds = 0
    warm_up()  # while the caller reads its first frame
    parent = mp.parent_process()
    while not broken:
        try:
            item = requests.get(timeout=1.0)
        except queue.Empty:
            if parent is not None and not parent.is_alive():
                return
            continue
        if item is None:
            break
        seq, method, args, want_progress = item
        try:
            kwargs = {}
            if want_progress:
                kwargs["progress"] = functools.partial(_report_progress, replies, seq)
            rounds += method == "round"
            fault.strike(seq, rounds if method == "round" else 0)
            value = _REQUESTS[method](server, *args, **kwargs)
            if fault.drops(seq):
                continue
            replies.put(("ok", seq, value))
        except BaseException as exc:  # reported to the parent, which raises it
            replies.put(("error", seq, f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
    replies.put(("exit", -1, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))


class RemoteMap:
    """:class:`MapServer` in a process of its own (a :class:`MapClient`); requests and
    replies go through queues (their feeder threads send big arrays without blocking the
    caller).

    Whatever happens to the process, a wait ends within seconds: a dead process (killed,
    out of memory), one stopped for :data:`STOPPED_GRACE_S`, a reply it could not send,
    and a SIGINT/SIGTERM (``stop_requested``) not answered within :data:`STOP_GRACE_S`
    each raise :class:`MappingError`, and the process is then put down."""

    background = True

    def __init__(
        self,
        camera: PinholeCamera,
        cfg: SlamConfig,
        threads: int = 1,
        max_pending: int = 2,
        stop_requested: Callable[[], bool] | None = None,
    ):
        ctx = map_process.context()  # forked from a server with torch imported
        stopped = map_process.stopped_server()
        if stopped is not None:
            raise MappingError(f"{_server_stopped(stopped)}, and run again")
        self._requests = ctx.Queue()
        self._replies = ctx.Queue()
        self._process = ctx.Process(
            target=_serve,
            args=(
                self._requests,
                self._replies,
                camera.to_dict(),
                cfg,
                threads,
                torch.are_deterministic_algorithms_enabled(),
            ),
            name="nid-map",
            daemon=True,
        )
        self._process.start()
        self._waiting: deque[tuple[int, Reply, Callable | None]] = deque()
        self._rounds: deque[Reply] = deque()
        self._seq = 0
        self.max_pending = max(1, max_pending)
        self.stop_requested = stop_requested or (lambda: False)
        self._wait_seconds = 0.0
        self._peak_rss_mb = 0.0
        self._seen_rss_mb = 0.0
        """The process's peak memory as last read from /proc while it ran."""
        self._closed = False
        self.failed: str | None = None
        """Why the process failed, once it has (later calls fail at once)."""

    def create(self, lo: np.ndarray, hi: np.ndarray) -> Reply[None]:
        return self._send("create", (lo, hi))

    def add_keyframe(self, k: int, color_rgb: np.ndarray, depth_m: np.ndarray) -> Reply[None]:
        return self._send("add_keyframe", (k, color_rgb, depth_m))

    def round(self, req: RoundRequest, progress: Progress | None = None) -> Reply[RoundResult]:
        if self.failed is None:
            self._bound_rounds()
        reply: Reply[RoundResult] = self._send("round", (req,), progress)
        if reply._owner is not None:
            self._rounds.append(reply)
        return reply

    def grow(self, lo: np.ndarray, hi: np.ndarray) -> Reply[None]:
        return self._send("grow", (lo, hi))

    def state(self) -> Reply[dict]:
        return self._send("state", ())

    def load(self, state: dict) -> Reply[None]:
        return self._send("load", (state,))

    def scene_map(self) -> SceneMap | None:
        return None  # it lives in the mapping process

    def busy(self) -> bool:
        self._drop_finished_rounds()
        return bool(self._rounds)

    @property
    def wait_seconds(self) -> float:
        """Time the caller spent blocked on the mapping process (``log.jsonl``'s
        ``run.map_wait_s``): how far mapping held tracking back."""
        return self._wait_seconds

    def _drop_finished_rounds(self) -> None:
        while self._rounds and self._rounds[0].done:
            self._rounds.popleft()

    def _bound_rounds(self) -> None:
        """At most ``max_pending`` rounds wait or run: wait for the oldest beyond that."""
        self._drop_finished_rounds()
        if len(self._rounds) >= self.max_pending:
            t0 = time.perf_counter()
            while not self._rounds[0].done:
                self.poll(block=True)
            self._wait_seconds += time.perf_counter() - t0
            self._rounds.popleft()

    def _send(self, method: str, args: tuple, progress: Progress | None = None) -> Reply[Any]:
        if self.failed is not None:  # the error is the reply's, raised where it is read
            return Reply.failed(MappingError(self.failed))
        reply: Reply[Any] = Reply(self)
        self._note_memory()
        self._seq += 1
        self._waiting.append((self._seq, reply, progress))
        self._requests.put((self._seq, method, args, progress is not None))
        return reply

    def _note_memory(self) -> dict[str, str]:
        """The process's /proc status, its peak memory noted (gone once it has died, so
        read at every request too: a process ready at once may be killed before any
        wait has read it)."""
        status = _proc_status(self._process.pid) if self._process.pid else {}
        hwm = status.get("VmHWM", "0 kB").split()
        if hwm and hwm[0].isdigit():
            self._seen_rss_mb = max(self._seen_rss_mb, int(hwm[0]) / 1024)
        return status

    def _watch(self, since: float) -> None:
        """Checks while waiting (``since``: when this wait began): the process alive and
        running, no stop request left unanswered too long."""
        status = self._note_memory()
        if not self._process.is_alive():
            self._fail(_describe_exit(self._process.exitcode, self._seen_rss_mb))
        waited = time.monotonic() - since
        self._watch_server()
        if status.get("State", "").startswith("T") and waited > STOPPED_GRACE_S:
            self._fail(
                f"the mapping process (pid {self._process.pid}) is stopped (SIGSTOP or "
                f"SIGTSTP) and has not answered for {waited:.0f} s"
            )
        if self.stop_requested():
            if self._stop_since is None:
                self._stop_since = time.monotonic()
            elif time.monotonic() - self._stop_since > STOP_GRACE_S:
                self._fail(
                    f"the mapping process did not answer within {STOP_GRACE_S:.0f} s of the "
                    "stop request"
                )

    _stop_since: float | None = None

    _server_checked = 0.0

    def _watch_server(self) -> None:
        """A stopped forkserver is a failure at once: nothing but a signal to it alone
        stops it (Ctrl-Z stops and continues the whole process group), and the run could
        not end, its exit waiting on the server to report the mapping process's end.
        Read from /proc at most once a second."""
        now = time.monotonic()
        if now - self._server_checked < 1.0:
            return
        self._server_checked = now
        stopped = map_process.stopped_server()
        if stopped is not None:
            self._fail(_server_stopped(stopped))

    def poll(self, block: bool = False) -> None:
        """Take the replies that have arrived (with ``block``, wait for at least one)."""
        self._watch_server()
        since = time.monotonic()
        while self._waiting:
            if self.failed is not None:
                raise MappingError(self.failed)
            try:
                msg = self._replies.get(timeout=0.5) if block else self._replies.get_nowait()
            except queue.Empty:
                if block:
                    self._watch(since)
                    continue
                if not self._process.is_alive():
                    self._watch(since)
                return
            except (OSError, EOFError, ValueError) as exc:  # the pipe broke under us
                self._fail(f"lost the connection to the mapping process ({exc})")
            kind, seq = msg[0], msg[1]
            expected, reply, progress = self._waiting[0]
            if kind == "progress":
                if progress is not None and seq == expected:
                    progress(msg[2], msg[3])
                continue
            if kind == "lost":
                self._fail(f"the mapping process could not send its reply ({msg[2]})")
            if seq != expected:
                self._fail(
                    f"the mapping process's reply to request {expected} was lost (got one to {seq})"
                )
            self._waiting.popleft()
            if kind == "ok":
                reply._set(msg[2])
            else:
                text = str(msg[2])
                head = text.splitlines()[0] if text else "?"
                why = (
                    f"the mapping process ran out of memory ({head})"
                    if head.startswith("MemoryError")
                    else f"mapping failed: {head}"
                )
                reply._set(error=MappingError(why))
                log.debug("mapping process traceback:\n%s", text)
            block = False

    def _fail(self, why: str) -> None:
        """Fail every waiting reply, put the process down and raise."""
        self.failed = why
        while self._waiting:
            self._waiting.popleft()[1]._set(error=MappingError(why))
        self._shutdown(graceful=False)
        raise MappingError(why)

    def drain(self) -> None:
        """Wait until every request has been answered."""
        t0 = time.perf_counter()
        while self._waiting:
            self.poll(block=True)
        self._wait_seconds += time.perf_counter() - t0

    def close(self) -> None:
        """Stop the process (after what was sent); kill it if it does not stop."""
        self._shutdown(graceful=self.failed is None)

    def _shutdown(self, graceful: bool) -> None:
        if self._closed:
            return
        self._closed = True
        # Never let this process's exit wait on a feeder thread writing to a pipe that
        # nobody reads any more (a dead or stuck mapping process).
        self._requests.cancel_join_thread()
        if graceful and self._process.is_alive():
            self._requests.put(None)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                try:
                    msg = self._replies.get(timeout=0.5)
                except queue.Empty:
                    if not self._process.is_alive():
                        break
                    continue
                except (OSError, EOFError, ValueError):
                    break
                if msg[0] == "exit":
                    self._peak_rss_mb = float(msg[2])
                    break
            self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout=5.0)
        if self._process.is_alive() and map_process.stopped_server() is not None:
            # Killed, but only the stopped server could say so: end the server, and
            # tell multiprocessing, whose exit handler would otherwise join forever.
            if graceful:  # else the failure says so already
                log.warning("%s; it was ended", _server_stopped(map_process.server_pid() or 0))
            map_process.end_server()
            popen = getattr(self._process, "_popen", None)
            if popen is not None and getattr(popen, "returncode", 0) is None:
                popen.returncode = -signal.SIGKILL
        if not self._peak_rss_mb:
            self._peak_rss_mb = self._seen_rss_mb
        _register_again(self._requests, self._replies)
        _continue_tracker()
        self._requests.close()
        self._replies.close()

    @property
    def peak_rss_mb(self) -> float:
        """Peak memory of the mapping process (known after :meth:`close`)."""
        return self._peak_rss_mb
