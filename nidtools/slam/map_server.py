"""The map and its optimiser behind a small request interface, in this process or in a
mapping process of its own beside tracking.

Tracking never reads the map (the default ``slam.tracking.neural_iters: 0``): it
aligns frames to keyframes. So a frame's pose need not wait for mapping, and mapping
can run on another core. It does so in a *process*, not a thread: both sides are
Python loops over many small numpy/torch calls, and two threads contend for the GIL
so much that a mapping thread beside tracking bought nothing on 2 cores (59.5 s
against 59.9 s on fr1/rpy-200), while two processes run side by side at full speed.

:class:`MapServer` owns the map (a :class:`SceneMap`, its :class:`Mapper`), its random
generators and a copy of every keyframe's images. :class:`LocalMap` calls it directly
(one thread, or map feedback into tracking); :class:`RemoteMap` runs it in a spawned
process fed through queues. Requests run one at a time in the order they were sent,
each on the poses sent with it, and the server's generators are its own, so the map
is the same whatever the timing: the same run gives the same map and trajectory
with either kind, and a resumed run continues exactly.

Both kinds return :class:`Reply` handles; at most ``max_pending`` rounds wait or run
in the mapping process, and a further one waits for the oldest, so tracking runs at
most that far ahead of the map and the queues stay small.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import queue
import signal
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.slam.mapper import Mapper, MapRoundStats, MapSource, area_cdf
from nidtools.slam.maps import SceneMap, build_map, restore_map
from nidtools.threads import limit_threads


@dataclass
class RoundRequest:
    """One mapping round: which keyframes (with the poses to use), the current frame
    if it takes part, how many steps, and the box the map must first grow to."""

    keyframes: list[tuple[int, np.ndarray, bool]]
    """(keyframe index, T_world_cam (4, 4), may refine its pose)."""
    current: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    """(colour (H, W, 3) uint8, depth (H, W) float32 m, T_world_cam), or None."""
    iterations: int
    first: bool = False
    grow: tuple[np.ndarray, np.ndarray] | None = None


@dataclass
class RoundResult:
    stats: MapRoundStats
    seconds: float
    refined: list[int]
    """The request's keyframes (with valid pixels) that may refine their poses:
    ``stats.pose_updates`` follows them when the round refined poses."""


class MapServer:
    """The neural map, its optimiser, its generators and the keyframes it learns from."""

    def __init__(self, camera: PinholeCamera, cfg: SlamConfig):
        self.camera = camera
        self.cfg = cfg
        self.nmap: SceneMap | None = None
        self.mapper: Mapper | None = None
        self.keyframes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        """Keyframe index -> (colour, depth); valid pixels and sampling weights are made
        per round (about 1 ms a frame) rather than kept (3 MB a keyframe)."""
        self.rng = np.random.default_rng([cfg.seed, 1])
        self.generator = torch.Generator().manual_seed(cfg.seed + 1)

    def create(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """A fresh map covering the world box [lo, hi] (metres)."""
        self.nmap = build_map(self.cfg.map, lo, hi, self.cfg.seed)
        self.mapper = Mapper(self.nmap, self.camera, self.cfg.mapping, self.cfg.render)

    def add_keyframe(self, k: int, color_rgb: np.ndarray, depth_m: np.ndarray) -> None:
        self.keyframes[k] = (color_rgb, depth_m)

    def _source(
        self, color_rgb: np.ndarray, depth_m: np.ndarray, T: np.ndarray, refine: bool = False
    ) -> MapSource:
        valid = np.flatnonzero(depth_m.reshape(-1) > 0)
        area = self.cfg.mapping.pixel_sampling == "area"
        cdf = area_cdf(depth_m, valid) if area and valid.size else None
        return MapSource(color_rgb, depth_m, valid, T, refine, cdf)

    def round(
        self, req: RoundRequest, progress: Callable[[int, int], None] | None = None
    ) -> RoundResult:
        assert self.mapper is not None, "a round before the map was created"
        t0 = time.perf_counter()
        if req.grow is not None:
            self.grow(*req.grow)
        sources = [self._source(*self.keyframes[k], T, refine) for k, T, refine in req.keyframes]
        # The mapper skips frames without valid pixels; its pose updates follow the rest.
        refined = [
            k for (k, _, refine), s in zip(req.keyframes, sources, strict=True)
            if refine and s.valid_flat.size > 0
        ]  # fmt: skip
        if req.current is not None:
            sources.append(self._source(*req.current))
        stats = self.mapper.round(
            sources, req.iterations, req.first, self.generator, self.rng, progress
        )
        return RoundResult(stats, time.perf_counter() - t0, refined)

    def grow(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Extend the map to cover [lo, hi] (new features from the server's generator)."""
        if self.mapper is not None and self.mapper.nmap.grow_to(lo, hi, self.generator):
            self.mapper.rebuild_optimizer()

    def state(self) -> dict:
        """The map, its optimiser and generators, as checkpoint entries."""
        return {
            "map": None if self.nmap is None else self.nmap.state_dict(),
            "map_geometry": None if self.nmap is None else self.nmap.describe(),
            "optimizer": None if self.mapper is None else self.mapper.optimizer_state(),
            "map_rng": self.rng.bit_generator.state,
            "map_generator": self.generator.get_state(),
        }

    def load(self, state: dict) -> None:
        if state["map"] is not None:
            self.nmap = restore_map(self.cfg.map, state["map_geometry"], state["map"])
            self.mapper = Mapper(self.nmap, self.camera, self.cfg.mapping, self.cfg.render)
            self.mapper.load_optimizer_state(state["optimizer"])
        self.rng.bit_generator.state = state["map_rng"]
        self.generator.set_state(state["map_generator"])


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
    """Have Linux kill this process when its parent dies (``PR_SET_PDEATHSIG``), so a
    killed ``nid slam`` leaves no mapping process behind; elsewhere the serve loop
    notices within a second."""
    try:
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def warm_up() -> None:
    """Pay torch's one-off costs before the first frame needs them: the first
    optimiser imports ``torch._dynamo`` (1.3 s here) and the first kernels initialise."""
    p = torch.nn.Parameter(torch.zeros(8, 8))
    opt = torch.optim.Adam([p], fused=True)
    (p * 2).sum().backward()
    opt.step()


class MappingError(RuntimeError):
    """The mapping process failed or died."""


class Reply:
    """The answer to one request, available once :attr:`done`."""

    def __init__(self, owner: LocalMap | RemoteMap | None = None):
        self._owner = owner
        self._done = owner is None
        self._value: Any = None
        self._error: BaseException | None = None

    def _set(self, value: Any = None, error: BaseException | None = None) -> None:
        self._value, self._error, self._done = value, error, True

    @property
    def done(self) -> bool:
        if not self._done and self._owner is not None:
            self._owner.poll()
        return self._done

    def result(self) -> Any:
        """The value (waits for it); re-raises the request's error."""
        while not self._done:
            assert self._owner is not None  # a reply without an owner is born done
            self._owner.poll(block=True)
        if self._error is not None:
            raise self._error
        return self._value


class LocalMap:
    """:class:`MapServer` called directly, in the calling thread."""

    background = False

    def __init__(self, camera: PinholeCamera, cfg: SlamConfig):
        self.server = MapServer(camera, cfg)
        self.wait_seconds = 0.0
        """Always 0: requests run in the caller."""

    def call(self, method: str, *args: Any, progress=None) -> Reply:
        reply = Reply()
        kwargs = {"progress": progress} if progress is not None else {}
        reply._set(getattr(self.server, method)(*args, **kwargs))
        return reply

    def poll(self, block: bool = False) -> None:
        pass

    def drain(self) -> None:
        pass

    def close(self) -> None:
        pass

    @property
    def peak_rss_mb(self) -> float:
        return 0.0


def _serve(requests: mp.Queue, replies: mp.Queue, camera: dict, cfg: SlamConfig, threads: int):
    """The mapping process: answer requests in order until ``None`` arrives, or until
    the parent is gone (killed: it never sends ``None``)."""
    # The parent decides when to stop (it checkpoints first), also when a scheduler
    # signals the whole process group; it dies with the parent (SIGKILL) in any case.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent()
    keep_freed_memory()
    limit_threads(threads)
    server = MapServer(PinholeCamera.from_dict(camera), cfg)
    warm_up()  # while the caller reads its first frame
    parent = mp.parent_process()
    while True:
        try:
            item = requests.get(timeout=1.0)
        except queue.Empty:
            if parent is not None and not parent.is_alive():
                return
            continue
        if item is None:
            break
        method, args, want_progress = item
        try:
            kwargs = {}
            if want_progress:
                kwargs["progress"] = lambda done, total: replies.put(("progress", done, total))
            replies.put(("ok", getattr(server, method)(*args, **kwargs)))
        except BaseException as exc:  # reported to the parent, which raises it
            replies.put(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
    import resource

    replies.put(("exit", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))


class RemoteMap:
    """:class:`MapServer` in a spawned process; requests and replies go through queues
    (their feeder threads send big arrays without blocking the caller)."""

    background = True

    def __init__(
        self, camera: PinholeCamera, cfg: SlamConfig, threads: int = 1, max_pending: int = 2
    ):
        ctx = mp.get_context("spawn")  # no fork of a process with OpenMP threads
        self._requests = ctx.Queue()
        self._replies = ctx.Queue()
        self._process = ctx.Process(
            target=_serve,
            args=(self._requests, self._replies, camera.to_dict(), cfg, threads),
            name="nid-map",
            daemon=True,
        )
        self._process.start()
        self._waiting: deque[tuple[Reply, Callable | None]] = deque()
        self._rounds: deque[Reply] = deque()
        self.max_pending = max(1, max_pending)
        self.wait_seconds = 0.0
        """Time the caller spent blocked on the mapping process (``log.jsonl``'s
        ``run.map_wait_s``): how far mapping held tracking back."""
        self._peak_rss_mb = 0.0
        self._closed = False

    def call(self, method: str, *args: Any, progress=None) -> Reply:
        if method == "round":
            while self._rounds and self._rounds[0].done:
                self._rounds.popleft()
            if len(self._rounds) >= self.max_pending:
                t0 = time.perf_counter()
                while not self._rounds[0].done:
                    self.poll(block=True)
                self.wait_seconds += time.perf_counter() - t0
                self._rounds.popleft()
        reply = Reply(self)
        self._waiting.append((reply, progress))
        self._requests.put((method, args, progress is not None))
        if method == "round":
            self._rounds.append(reply)
        return reply

    def poll(self, block: bool = False) -> None:
        """Take the replies that have arrived (with ``block``, wait for at least one)."""
        while self._waiting:
            try:
                msg = self._replies.get(timeout=1.0) if block else self._replies.get_nowait()
            except queue.Empty:
                if block and not self._process.is_alive():
                    self._fail(f"the mapping process died (exit code {self._process.exitcode})")
                if block:
                    continue
                return
            reply, progress = self._waiting[0]
            if msg[0] == "progress":
                if progress is not None:
                    progress(msg[1], msg[2])
                continue
            self._waiting.popleft()
            if msg[0] == "ok":
                reply._set(msg[1])
            else:
                reply._set(error=MappingError(f"mapping failed: {msg[1]}"))
            block = False

    def _fail(self, why: str) -> None:
        while self._waiting:
            self._waiting.popleft()[0]._set(error=MappingError(why))
        raise MappingError(why)

    def drain(self) -> None:
        """Wait until every request has been answered."""
        t0 = time.perf_counter()
        while self._waiting:
            self.poll(block=True)
        self.wait_seconds += time.perf_counter() - t0

    def close(self) -> None:
        """Stop the process (after what was sent); kill it if it does not stop."""
        if self._closed:
            return
        self._closed = True
        if self._process.is_alive():
            self._requests.put(None)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                try:
                    msg = self._replies.get(timeout=0.5)
                except queue.Empty:
                    if not self._process.is_alive():
                        break
                    continue
                if msg[0] == "exit":
                    self._peak_rss_mb = float(msg[1])
                    break
            self._process.join(timeout=5.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join()
        self._requests.close()
        self._replies.close()

    @property
    def peak_rss_mb(self) -> float:
        """Peak memory of the mapping process (known after :meth:`close`)."""
        return self._peak_rss_mb
