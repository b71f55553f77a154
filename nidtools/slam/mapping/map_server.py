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
(one thread, or map feedback into tracking);
:class:`~nidtools.slam.mapping.remote_map.RemoteMap` runs it in a process of its own (forked
from a server that imported torch, :mod:`~nidtools.slam.mapping.map_process`) fed through
queues. Requests run one at a time in the order they were sent, each on the poses sent
with it, and the server's generators are its own, so the map is the same whatever the
timing: the same run gives the same map and trajectory with either kind, and a resumed
run continues exactly.

Both kinds return :class:`Reply` handles; at most ``max_pending`` rounds wait or run
in the mapping process, and a further one waits for the oldest, so tracking runs at
most that far ahead of the map and the queues stay small.
"""

from __future__ import annotations

import copy
import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
import torch

from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.errors import NidError
from nidtools.slam.mapping.mapper import Mapper, MapRoundStats, MapSource, area_cdf
from nidtools.slam.mapping.maps import SceneMap, build_map, restore_map

log = logging.getLogger(__name__)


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


def _generators(cfg: SlamConfig) -> tuple[np.random.Generator, torch.Generator]:
    """The map's own random generators (seeded apart from tracking's)."""
    return np.random.default_rng([cfg.seed, 1]), torch.Generator().manual_seed(cfg.seed + 1)


class MapServer:
    """The neural map, its optimiser, its generators and the keyframes it learns from."""

    def __init__(self, camera: PinholeCamera, cfg: SlamConfig):
        self.camera = camera
        self.cfg = cfg
        self.nmap: SceneMap | None = None
        self.mapper: Mapper | None = None
        self.keyframes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        """Keyframe index -> (colour, depth)."""
        self._sampling: OrderedDict[int, tuple[np.ndarray, np.ndarray | None]] = OrderedDict()
        """Keyframe index -> (valid pixels, sampling weights) of the ``SAMPLING_CACHE``
        keyframes used last (5 MB each at 640x480, so not kept for every keyframe)."""
        self.rng, self.generator = _generators(cfg)

    def create(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """A fresh map covering the world box [lo, hi] (metres)."""
        self.nmap = build_map(self.cfg.map, lo, hi, self.cfg.seed)
        self.mapper = Mapper(self.nmap, self.camera, self.cfg.mapping, self.cfg.render)

    def add_keyframe(self, k: int, color_rgb: np.ndarray, depth_m: np.ndarray) -> None:
        self.keyframes[k] = (color_rgb, depth_m)
        self._sampling.pop(k, None)

    def _sampling_of(self, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """A frame's valid pixels (flat indices) and sampling weights (about 1 ms)."""
        valid = np.flatnonzero(depth_m.reshape(-1) > 0)
        area = self.cfg.mapping.pixel_sampling == "area"
        return valid, area_cdf(depth_m, valid) if area and valid.size else None

    def _keyframe_source(self, k: int, T: np.ndarray, refine: bool) -> MapSource:
        color_rgb, depth_m = self.keyframes[k]
        sampling = self._sampling.get(k)
        if sampling is None:
            sampling = self._sampling[k] = self._sampling_of(depth_m)
            while len(self._sampling) > SAMPLING_CACHE:
                self._sampling.popitem(last=False)
        else:
            self._sampling.move_to_end(k)
        return MapSource(color_rgb, depth_m, sampling[0], T, refine, sampling[1])

    def round(
        self, req: RoundRequest, progress: Callable[[int, int], None] | None = None
    ) -> RoundResult:
        assert self.mapper is not None, "a round before the map was created"
        t0 = time.perf_counter()
        if req.grow is not None:
            self.grow(*req.grow)
        sources = [self._keyframe_source(k, T, refine) for k, T, refine in req.keyframes]
        # The mapper skips frames without valid pixels; its pose updates follow the rest.
        refined = [
            k for (k, _, refine), s in zip(req.keyframes, sources, strict=True)
            if refine and s.valid_flat.size > 0
        ]  # fmt: skip
        if req.current is not None:
            color_rgb, depth_m, T = req.current
            valid, cdf = self._sampling_of(depth_m)
            sources.append(MapSource(color_rgb, depth_m, valid, T, False, cdf))
        stats = self.mapper.round(
            sources, req.iterations, req.first, self.generator, self.rng, progress
        )
        return RoundResult(stats, time.perf_counter() - t0, refined)

    def grow(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Extend the map to cover [lo, hi] (new features from the server's generator)."""
        if self.mapper is not None and self.mapper.nmap.grow_to(lo, hi, self.generator):
            self.mapper.rebuild_optimizer()

    def state(self) -> dict:
        """The map, its optimiser and generators, as checkpoint entries: copies, which
        later rounds leave as they are. (Sent through a queue, a tensor's storage is
        shared, not copied; the live map's would change under a checkpoint written
        while mapping goes on, as at ``slam.pace: realtime``: a torn file, CRC failed.)"""
        return {
            "map": None if self.nmap is None else copy.deepcopy(self.nmap.state_dict()),
            "map_geometry": None if self.nmap is None else self.nmap.describe(),
            "optimizer": (
                None if self.mapper is None else copy.deepcopy(self.mapper.optimizer_state())
            ),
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


def empty_map_state(cfg: SlamConfig) -> dict:
    """The map entries of a checkpoint without a map (its generators as a fresh server's):
    what a checkpoint holds when the mapping process failed before any map was saved;
    resuming from it rebuilds the map from the keyframes."""
    rng, generator = _generators(cfg)
    return {
        "map": None,
        "map_geometry": None,
        "optimizer": None,
        "map_rng": rng.bit_generator.state,
        "map_generator": generator.get_state(),
    }


SAMPLING_CACHE = 12
"""Keyframes whose valid pixels and sampling weights the server keeps (the ones used
last; up to 60 MB at 640x480). A round samples four keyframes beside the frame, mostly
the last rounds' ones: of the keyframe sources a cache of 8 / 16 would have served 75% /
97% on fr1/rpy first 200 and 99% on the synthetic loop. A round's time outside its steps
(2026-12-22, alternating with the code before): fr1/rpy first 200 3.63-3.81 -> 1.70-1.74
ms (x3), from 600 4.54 -> 2.56, the crowd from 600 2.70 -> 1.61, the synthetic loop
3.23 -> 1.28, the hand-held room 2.19 -> 0.57; maps and optimiser states bit-identical."""


class MappingError(NidError):
    """The mapping process failed, died, stopped or stopped answering; the message says
    which (and, where it is known, the memory it had reached)."""


T = TypeVar("T")


class _Poller(Protocol):
    """Who answers a :class:`Reply` (a :class:`~nidtools.slam.mapping.remote_map.RemoteMap`)."""

    def poll(self, block: bool = False) -> None: ...


class Reply(Generic[T]):
    """The answer to one request, available once :attr:`done`."""

    def __init__(self, owner: _Poller | None = None):
        self._owner = owner
        self._done = owner is None
        self._value: Any = None
        self._error: BaseException | None = None

    def _set(self, value: Any = None, error: BaseException | None = None) -> None:
        self._value, self._error, self._done = value, error, True

    @classmethod
    def failed(cls, error: BaseException) -> Reply[Any]:
        """A reply born done, holding an error (raised where it is read)."""
        reply: Reply[Any] = cls()
        reply._set(error=error)
        return reply

    @property
    def done(self) -> bool:
        if not self._done and self._owner is not None:
            self._owner.poll()
        return self._done

    def result(self) -> T:
        """The value (waits for it); re-raises the request's error."""
        while not self._done:
            assert self._owner is not None  # a reply without an owner is born done
            self._owner.poll(block=True)
        if self._error is not None:
            raise self._error
        return self._value


Progress = Callable[[int, int], None]
"""Called with (steps done, steps) while a mapping round runs."""


class MapClient(Protocol):
    """What :class:`~nidtools.slam.system.SlamSystem` asks of the map, wherever it runs:
    :class:`LocalMap` (this thread) and :class:`~nidtools.slam.mapping.remote_map.RemoteMap` (a
    process of its own) both implement it, so a call site is checked by the type
    checker, not spelled as a string.

    Every request returns a :class:`Reply`; requests run in the order they are made.
    """

    background: bool
    """Whether requests run beside the caller (a reply may not be done yet)."""

    def create(self, lo: np.ndarray, hi: np.ndarray) -> Reply[None]:
        """A fresh map covering the world box [lo, hi] (metres)."""
        ...

    def add_keyframe(self, k: int, color_rgb: np.ndarray, depth_m: np.ndarray) -> Reply[None]:
        """Keyframe ``k``'s images, for the rounds that name it."""
        ...

    def round(self, req: RoundRequest, progress: Progress | None = None) -> Reply[RoundResult]:
        """One mapping round (see :class:`RoundRequest`)."""
        ...

    def grow(self, lo: np.ndarray, hi: np.ndarray) -> Reply[None]:
        """Extend the map to cover [lo, hi]."""
        ...

    def state(self) -> Reply[dict]:
        """The map, its optimiser and generators, as checkpoint entries."""
        ...

    def load(self, state: dict) -> Reply[None]:
        """Continue from :meth:`state`'s entries."""
        ...

    def scene_map(self) -> SceneMap | None:
        """The map itself where it lives in this process (neural tracking reads it), else
        None."""
        ...

    def busy(self) -> bool:
        """Whether a mapping round sent earlier is still waiting or running."""
        ...

    def drain(self) -> None:
        """Wait until every request has been answered."""
        ...

    def close(self) -> None:
        """Stop serving (after what was sent)."""
        ...

    @property
    def wait_seconds(self) -> float:
        """Time the caller spent blocked on the map."""
        ...

    @property
    def peak_rss_mb(self) -> float:
        """Peak memory of the process the map ran in, if not this one (after close)."""
        ...


def _done(value: T) -> Reply[T]:
    reply: Reply[T] = Reply()
    reply._set(value)
    return reply


class LocalMap:
    """:class:`MapServer` called directly, in the calling thread (a :class:`MapClient`)."""

    background = False

    def __init__(self, camera: PinholeCamera, cfg: SlamConfig):
        self.server = MapServer(camera, cfg)

    def create(self, lo: np.ndarray, hi: np.ndarray) -> Reply[None]:
        self.server.create(lo, hi)
        return _done(None)

    def add_keyframe(self, k: int, color_rgb: np.ndarray, depth_m: np.ndarray) -> Reply[None]:
        self.server.add_keyframe(k, color_rgb, depth_m)
        return _done(None)

    def round(self, req: RoundRequest, progress: Progress | None = None) -> Reply[RoundResult]:
        return _done(self.server.round(req, progress))

    def grow(self, lo: np.ndarray, hi: np.ndarray) -> Reply[None]:
        self.server.grow(lo, hi)
        return _done(None)

    def state(self) -> Reply[dict]:
        return _done(self.server.state())

    def load(self, state: dict) -> Reply[None]:
        self.server.load(state)
        return _done(None)

    def scene_map(self) -> SceneMap | None:
        return self.server.nmap

    def busy(self) -> bool:
        return False  # requests run in the caller

    def drain(self) -> None:
        pass

    def close(self) -> None:
        pass

    @property
    def wait_seconds(self) -> float:
        return 0.0  # requests run in the caller

    @property
    def peak_rss_mb(self) -> float:
        return 0.0
