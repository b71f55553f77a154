"""What the slam stage and ``extract-mesh`` ask of a scene representation.

:class:`SceneMap` is the one interface between a map and its users: the renderer
(:mod:`nidtools.slam.mapping.render`) queries it along rays and composites what it returns,
the mapper (:mod:`nidtools.slam.mapping.mapper`) optimises its parameter groups on the
schedule it gives, the map server grows it and stores it, and ``extract-mesh``
decodes its occupancy on a lattice. Nothing outside a map's own module knows how it
stores the scene (grids, a hash table, an SDF network, Gaussians).

A representation is one module with a :class:`SceneMap` subclass and its config class
(a :class:`~nidtools.config.MapConfig` subclass, :attr:`SceneMap.config_class`) plus one
entry in :data:`nidtools.slam.mapping.maps.MAP_KINDS`.

Every map answers an occupancy in [0, 1] per point (:meth:`SceneMap.to_occupancy` of its
raw field): ``extract-mesh`` takes its ``mesh.level`` iso-surface, so it must rise through
``mesh.level`` across a surface (a signed-distance map squashes its distance,
``sigmoid(-sdf / s)``). How the samples of a ray are composited, and what the mapper
supervises besides the rendered depth and colour, the map says itself:
:meth:`SceneMap.ray_weights` (by default NICE-SLAM's occupancy compositing, ``w_i = o_i
prod_{j<i} (1 - o_j)``) and :meth:`SceneMap.geometry_loss` (by default a direct
free-space / surface term on the occupancy); an SDF map gives bell-shaped weights around
its zero crossing and supervises its distance in a truncation band (Co-SLAM's losses).

Conventions: points are (N, 3) float32 world coordinates (the slam world frame,
metres); "the box" is the axis-aligned region the map covers, ``bounds``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from nidtools.config import MapConfig, MappingConfig, RenderConfig, from_dict, to_dict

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
    config_class: ClassVar[type[MapConfig]]
    """Its ``slam.map`` section: :class:`~nidtools.config.MapConfig` plus its own keys.
    The classmethods below are given an instance of it."""

    @classmethod
    def settings(cls, cfg: MapConfig) -> Any:
        """``cfg`` as this kind's :attr:`config_class` (checked and resolved if it is
        not one already; :class:`~nidtools.errors.ConfigError` on a bad key)."""
        if isinstance(cfg, cls.config_class):
            return cfg
        return from_dict(cls.config_class, to_dict(cfg), "slam.map")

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

    # --------------------------------------------------------- how it is rendered
    def ray_weights(self, occupancy: torch.Tensor) -> torch.Tensor:
        """(R, S) compositing weights of ray samples from their occupancies (R, S), the
        samples sorted along each ray (0 outside the box). The renderer's depth, colour
        and variance are ``sum_i w_i x_i``.

        By default NICE-SLAM's: ``w_i = o_i prod_{j<i} (1 - o_j)``, whatever the sample
        spacing, not normalised (a ray that sees no surface renders depth 0, so the depth
        loss itself teaches the map that free space is empty)."""
        R = occupancy.shape[0]
        # An exclusive cumulative product.
        trans = torch.cumprod(
            torch.cat([torch.ones(R, 1, dtype=occupancy.dtype), 1 - occupancy + 1e-10], dim=1),
            dim=1,
        )[:, :-1]
        return occupancy * trans

    def geometry_loss(
        self,
        occupancy: torch.Tensor,
        z: torch.Tensor,
        depth: torch.Tensor,
        cfg: MappingConfig,
        render_cfg: RenderConfig,
    ) -> torch.Tensor | None:
        """A mapping step's loss on the samples themselves, added to the rendered depth
        and colour losses (None: no such term).

        Args:
            occupancy: (R, S) of the samples (:meth:`ray_weights`' input).
            z: (R, S) their z-depths; depth: (R,) the measured depth of each ray.

        By default ``mapping.free_space_weight`` times the log-loss that the occupancy
        is 0 in front of the measured surface (beyond ``mapping.free_band_m``) and 1 in
        the ``render.tau3_m`` behind it."""
        if cfg.free_space_weight <= 0:
            return None
        occ = occupancy.clamp(1e-5, 1 - 1e-5)
        dd = depth[:, None]
        free = z < dd - cfg.free_band_m
        solid = (z > dd + cfg.free_band_m) & (z < dd + cfg.free_band_m + render_cfg.tau3_m)
        l_occ = -(
            torch.log(1 - occ[free]).sum() / free.sum().clamp(min=1)
            + torch.log(occ[solid]).sum() / solid.sum().clamp(min=1)
        )
        return cfg.free_space_weight * l_occ

    # ------------------------------------------------------------ its schedule
    def schedule(self, iterations: int, first: bool) -> list[tuple[Detail, bool]]:
        """(detail, with colour) for each step of a mapping round; ``first``: the round
        that builds the map from nothing. By default every step uses everything."""
        return [(None, True)] * iterations
