"""Scene representations, chosen by ``slam.map.kind`` from :data:`MAP_KINDS`:

* ``grids``: NICE-SLAM's multi-resolution dense feature grids with MLP decoders and
  occupancy rendering (:mod:`nidtools.slam.mapping.maps.grids`; the paper's map).

Each is a :class:`~nidtools.slam.mapping.maps.base.SceneMap` with its config class beside it
(a :class:`~nidtools.config.MapConfig` subclass holding its own keys); build one with
:func:`build_map`, rebuild a stored one with :func:`restore_map`. A new kind is one
module plus one entry in :data:`nidtools.registry.MAP_KINDS` (or, from outside nidtools,
an entry point in the ``nidtools.map_kinds`` group, or :func:`register_map_kind` from the
kind's own module, as a test does): the config, the renderer, the mapper, the map server,
checkpoints and ``extract-mesh`` take it as it is.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nidtools.config import Config, MapConfig
from nidtools.registry import MAP_KINDS
from nidtools.slam.mapping.maps.base import Detail, SceneMap

__all__ = [
    "MAP_KINDS",
    "Detail",
    "SceneMap",
    "build_map",
    "map_budget_bytes",
    "map_class",
    "map_config",
    "register_map_kind",
    "restore_map",
    "with_map_config",
]

DEFAULT_BUDGET_SHARE = 0.25
DEFAULT_BUDGET_MAX_BYTES = 8 << 30
"""With ``slam.map.max_memory_mb: null``: this share of the memory the process may use,
at most this much."""


def register_map_kind(kind: str, target: str) -> None:
    """Add a kind: ``target`` is ``module:class`` of its :class:`SceneMap` subclass. A
    kind registered from its own module at import is known wherever its config is
    unpickled (the mapping process imports that module to read the config)."""
    MAP_KINDS.register(kind, target)


def map_class(kind: str) -> type[SceneMap]:
    """The :class:`SceneMap` subclass of a ``slam.map.kind``."""
    return MAP_KINDS.load(kind)


def map_config(cfg: MapConfig) -> MapConfig:
    """The ``slam.map`` section as its kind's config class: every key checked and typed,
    the kind's defaults filled in, unknown keys refused (:class:`ConfigError`, naming
    ``slam.map.KEY``). A section already resolved is returned as it is."""
    return map_class(cfg.kind).settings(cfg)


def with_map_config(config: Config) -> Config:
    """``config`` with its ``slam.map`` section resolved (:func:`map_config`)."""
    resolved = map_config(config.slam.map)
    if resolved is config.slam.map:
        return config
    return dataclasses.replace(config, slam=dataclasses.replace(config.slam, map=resolved))


def build_map(cfg: MapConfig, lo: np.ndarray, hi: np.ndarray, seed: int) -> SceneMap:
    """A fresh map of kind ``cfg.kind`` covering the world box [lo, hi] (metres)."""
    return map_class(cfg.kind).create(map_config(cfg), lo, hi, seed)


def restore_map(cfg: MapConfig, description: dict, state: dict) -> SceneMap:
    """A stored map: its :meth:`~SceneMap.describe` output and state dict."""
    nmap = map_class(cfg.kind).from_description(map_config(cfg), description)
    nmap.load_state_dict(state)
    return nmap


def map_budget_bytes(cfg: MapConfig) -> int:
    """The map's memory budget in bytes (``slam.map.max_memory_mb``, or the default)."""
    if cfg.max_memory_mb is not None:
        return int(cfg.max_memory_mb * 1e6)
    from nidtools.memory import available_memory_bytes

    return int(min(DEFAULT_BUDGET_SHARE * available_memory_bytes(), DEFAULT_BUDGET_MAX_BYTES))
