"""What the slam stage and ``extract-mesh`` ask of a scene representation.

:class:`SceneMap` is the one interface between a map and its users: the renderer
(:mod:`nidtools.slam.render`) queries it along rays and composites what it returns,
the mapper (:mod:`nidtools.slam.mapper`) optimises its parameter groups on the
schedule it gives, the map server grows it and stores it, and ``extract-mesh``
decodes its occupancy on a lattice. Nothing outside a map's own module knows how it
stores the scene (grids, a hash table, an SDF network, Gaussians).

A representation is one module with a :class:`SceneMap` subclass plus one entry in
:data:`nidtools.slam.maps.MAP_KINDS` (and its name in ``MapConfig.kind``'s choices).

The contract is that of occupancy rendering (NICE-SLAM's): the renderer composites each
ray sample's occupancy as its opacity, ``w_i = o_i prod_{j<i} (1 - o_j)``, whatever the
spacing of the samples, and ``extract-mesh`` takes the ``mesh.level`` iso-surface of the
occupancy, so it must rise through ``mesh.level`` across a surface. A signed-distance map
fits by squashing its distance into such an occupancy (``sigmoid(-sdf / s)``); a map that
needs the sample spacing (a volume density, NeuS-style weights) needs a renderer that
passes it, which this interface does not have yet.

Conventions: points are (N, 3) float32 world coordinates (the slam world frame,
metres); "the box" is the axis-aligned region the map covers, ``bounds``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from nidtools.config import MapConfig

Detail = Any
"""A map's own level of detail for a query (the grids: which levels take part); the
values come from :meth:`SceneMap.schedule`, and ``None`` always means everything."""


class SceneMap(nn.Module, ABC):
    """A learnt scene: geometry and colour over an axis-aligned world box.

    Subclasses are :class:`torch.nn.Module` s, so ``state_dict``/``load_state_dict``
    and ``parameters()`` (tracking freezes them) come from torch.
    """

    kind: ClassVar[str]
    """The ``slam.map.kind`` that builds this class."""

    # ------------------------------------------------------------ construction
    @classmethod
    @abstractmethod
    def create(cls, cfg: MapConfig, lo: np.ndarray, hi: np.ndarray, seed: int) -> SceneMap:
        """A freshly initialised map covering at least the world box [lo, hi] (3,)."""

    @classmethod
    @abstractmethod
    def memory_bytes(cls, cfg: MapConfig, lo: np.ndarray, hi: np.ndarray) -> int:
        """Bytes a map covering [lo, hi] would take while mapping: its parameters with
        their gradients and optimiser state (what ``slam.map.max_memory_mb`` bounds)."""

    @abstractmethod
    def describe(self) -> dict:
        """Plain data (lists, numbers, strings) that, with the config, fixes the shapes
        of the state dict: stored in checkpoints as ``map_geometry``."""

    @classmethod
    @abstractmethod
    def from_description(cls, cfg: MapConfig, description: dict) -> SceneMap:
        """An uninitialised map shaped like ``description`` (load a state dict into it)."""

    @staticmethod
    @abstractmethod
    def summary(description: dict) -> str:
        """A line on a stored map for ``nid info``: its shape and box."""

    # ------------------------------------------------------------------ extent
    @property
    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): (3,) float64 world corners of the box, metres."""

    @abstractmethod
    def contains(self, points: torch.Tensor) -> torch.Tensor:
        """(N,) bool: points (N, 3) inside the box."""

    @abstractmethod
    def grow_to(
        self, lo: np.ndarray, hi: np.ndarray, generator: torch.Generator | None = None
    ) -> bool:
        """Extend the box to cover [lo, hi], keeping what was learnt; True if it grew.

        New parameters are drawn from ``generator``. Optimisers holding the old
        parameters must be rebuilt (:meth:`param_groups` again)."""

    # ----------------------------------------------------------------- queries
    @abstractmethod
    def query(
        self, points: torch.Tensor, detail: Detail = None, with_color: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The raw geometry field (N,) and colours (N, 3) in [0, 1] at points (N, 3);
        colours are None exactly when ``with_color`` is false. :meth:`to_occupancy` turns
        the field into occupancy. Points are inside the box, except with
        ``slam.render.drop_outside: false`` (an ablation), where the map decides what it
        answers outside (the grids: their border's features)."""

    @abstractmethod
    def to_occupancy(self, field: torch.Tensor) -> torch.Tensor:
        """(N,) occupancy in [0, 1] of the field :meth:`query` returns: the probability
        that a ray sample stops there, which the renderer composites as its opacity (an
        occupancy map squashes logits; an SDF map would squash its distance here)."""

    def occupancy(self, points: torch.Tensor, detail: Detail = None) -> torch.Tensor:
        """(N,) occupancy in [0, 1] at points (N, 3); 0 outside the box. ``extract-mesh``
        takes the ``mesh.level`` iso-surface of this."""
        inside = self.contains(points)
        out = torch.zeros(points.shape[0], dtype=points.dtype)
        if inside.any():
            field, _ = self.query(points[inside], detail, with_color=False)
            out[inside] = self.to_occupancy(field)
        return out

    # ------------------------------------------------------------ optimisation
    @abstractmethod
    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        """The parameters by learning-rate group, exactly the keys ``features``
        (``mapping.lr_grid``) and ``decoders`` (``mapping.lr_decoder``), each list in a
        fixed order (optimiser states in checkpoints follow it)."""

    def schedule(self, iterations: int, first: bool) -> list[tuple[Detail, bool]]:
        """(detail, with colour) for each step of a mapping round; ``first``: the round
        that builds the map from nothing. By default every step uses everything."""
        return [(None, True)] * iterations
