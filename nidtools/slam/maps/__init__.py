"""Scene representations, chosen by ``slam.map.kind`` from :data:`MAP_KINDS`:

* ``grids``: NICE-SLAM's multi-resolution dense feature grids with MLP decoders and
  occupancy rendering (:mod:`nidtools.slam.maps.grids`; the paper's map).

Each is a :class:`~nidtools.slam.maps.base.SceneMap`; build one with
:func:`build_map`, rebuild a stored one with :func:`restore_map`.
"""

from __future__ import annotations

import importlib

import numpy as np

from nidtools.config import MapConfig
from nidtools.slam.maps.base import Detail, SceneMap

__all__ = [
    "MAP_KINDS",
    "Detail",
    "SceneMap",
    "build_map",
    "map_budget_bytes",
    "map_class",
    "restore_map",
]

DEFAULT_BUDGET_SHARE = 0.25
DEFAULT_BUDGET_MAX_BYTES = 8 << 30
"""With ``slam.map.max_memory_mb: null``: this share of the memory the process may use,
at most this much."""

MAP_KINDS: dict[str, str] = {
    "grids": "nidtools.slam.maps.grids:GridMap",
}
"""``slam.map.kind`` -> ``module:class``, imported only when chosen."""


def map_class(kind: str) -> type[SceneMap]:
    """The :class:`SceneMap` subclass of a ``slam.map.kind``."""
    if kind not in MAP_KINDS:  # the config's Literal refuses this first; a bug if reached
        raise ValueError(f"unknown map kind {kind!r}; known: {', '.join(sorted(MAP_KINDS))}")
    module, name = MAP_KINDS[kind].split(":")
    return getattr(importlib.import_module(module), name)


def build_map(cfg: MapConfig, lo: np.ndarray, hi: np.ndarray, seed: int) -> SceneMap:
    """A fresh map of kind ``cfg.kind`` covering the world box [lo, hi] (metres)."""
    return map_class(cfg.kind).create(cfg, lo, hi, seed)


def restore_map(cfg: MapConfig, description: dict, state: dict) -> SceneMap:
    """A stored map: its :meth:`~SceneMap.describe` output and state dict."""
    nmap = map_class(cfg.kind).from_description(cfg, description)
    nmap.load_state_dict(state)
    return nmap


def map_budget_bytes(cfg: MapConfig) -> int:
    """The map's memory budget in bytes (``slam.map.max_memory_mb``, or the default)."""
    if cfg.max_memory_mb is not None:
        return int(cfg.max_memory_mb * 1e6)
    from nidtools.memory import available_memory_bytes

    return int(min(DEFAULT_BUDGET_SHARE * available_memory_bytes(), DEFAULT_BUDGET_MAX_BYTES))
