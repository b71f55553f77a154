"""``slam.map.kind: grids``, the paper's map (Method C; NICE-SLAM's grids, decoders trained online).

* Geometry: feature grids at three resolutions (coarse, mid, fine). Each level has
  its own small MLP decoder ``f^l`` that maps the interpolated feature to an
  occupancy logit; the logits are summed over the active levels and squashed,
  ``o(x) = sigmoid(sum_l f^l(G^l(x)))`` (the paper's eq. 1 sums occupancies; summing
  logits keeps ``o`` in [0, 1], as NICE-SLAM's mid + fine levels do).
* Colour: a grid and a decoder ``g``, ``c(x) = sigmoid(g(C(x)))`` (eq. 2). The grid
  sits on one geometry level's lattice (``GridSpec.color_level``: the mid one, 0.16 m,
  NICE-SLAM's colour resolution) and shares its table, so that level's geometry and
  the colour features are read by one fused gather.
* Rendering: the field is the summed logit; :meth:`GridMap.to_occupancy` squashes it.
* Mapping: the first round builds the map coarse to fine (NICE-SLAM's stages:
  :meth:`GridMap.schedule`); a query's ``detail`` is the tuple of levels taking part.

Decoders see features only (no positional input), as NICE-SLAM's do; no pretrained
weights exist here, so everything is trained online from the first frame.

All grids share one origin on the coarse lattice and voxel sizes that divide each
other, so growing the map keeps every level aligned.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal, cast

import numpy as np
import torch
from torch import nn

from nidtools.config import AtLeastOne, MapConfig, Positive
from nidtools.slam.mapping.maps.base import Detail, SceneMap
from nidtools.slam.mapping.maps.decoder import Decoder
from nidtools.slam.mapping.maps.feature_grid import FeatureGrid, interpolate

LEVELS = ("coarse", "mid", "fine")


@dataclass
class GridMapConfig(MapConfig):
    """``slam.map`` with ``kind: grids``: the keys of every map, and these."""

    voxel_m: list[Positive] = field(default_factory=lambda: [0.64, 0.16, 0.08])
    """Voxel edge of the coarse, mid and fine geometry grids; each divides the previous."""
    feature_dims: list[AtLeastOne] = field(default_factory=lambda: [8, 16, 16])
    color_dim: AtLeastOne = 16
    color_level: Literal["mid", "fine"] = "mid"
    """The lattice of the colour grid: ``mid`` (0.16 m, NICE-SLAM's colour resolution)
    or ``fine``. Geometry does not depend on it; ``mid`` halves the fine table, whose
    dense optimiser step and gradient dominate a mapping step's fixed cost."""
    hidden: AtLeastOne = 32
    """Width of the decoders' hidden layer."""


@dataclass(frozen=True)
class GridSpec:
    """Shape of the grids (the ``slam.map`` config section, as tuples; the defaults
    live in :class:`GridMapConfig` only)."""

    voxel_m: tuple[float, float, float]
    """Voxel edge of the coarse, mid and fine geometry grids (metres)."""
    feature_dims: tuple[int, int, int]
    color_dim: int
    hidden: int
    color_level: str
    """The geometry level whose lattice (and table) the colour grid shares."""

    @classmethod
    def from_config(cls, cfg: MapConfig) -> GridSpec:
        grids: GridMapConfig = GridMap.settings(cfg)
        v, f = grids.voxel_m, grids.feature_dims
        return cls(
            (float(v[0]), float(v[1]), float(v[2])),
            (int(f[0]), int(f[1]), int(f[2])),
            grids.color_dim,
            grids.hidden,
            grids.color_level,
        )


class GridMap(SceneMap):
    """Feature grids and decoders over an axis-aligned world box (``slam.map.kind: grids``).

    Args:
        lo, hi: (3,) world corners the map must cover, metres.
        spec: resolutions and sizes.
        seed: initialisation seed.
    """

    kind = "grids"
    config_class = GridMapConfig

    def __init__(self, lo: np.ndarray, hi: np.ndarray, spec: GridSpec, seed: int = 0):
        super().__init__()
        self.spec = spec
        gen = torch.Generator().manual_seed(seed)
        coarse = spec.voxel_m[0]
        origin = np.floor(np.asarray(lo, dtype=np.float64) / coarse) * coarse
        top = np.ceil(np.asarray(hi, dtype=np.float64) / coarse) * coarse
        self.grids = nn.ModuleDict()
        for name, voxel, dim in zip(LEVELS, spec.voxel_m, spec.feature_dims, strict=True):
            channels = dim + (spec.color_dim if name == spec.color_level else 0)
            nx, ny, nz = (round(float(v)) for v in (top - origin) / voxel)
            self.grids[name] = FeatureGrid(origin, voxel, (nx, ny, nz), channels, 0.01, gen)
        decoders = {
            name: Decoder(dim, spec.hidden, 1, gen)
            for name, dim in zip(LEVELS, spec.feature_dims, strict=True)
        }
        self.geo_decoders = nn.ModuleDict(decoders)
        self.color_decoder = Decoder(spec.color_dim, spec.hidden, 3, gen)
        # A prior towards empty space: an untrained map renders nothing, not a wall.
        with torch.no_grad():
            decoders["coarse"].last.bias.fill_(-3.0)

    def grid(self, name: str) -> FeatureGrid:
        """The level's grid (``grids`` is a ModuleDict, typed as holding any Module)."""
        return cast(FeatureGrid, self.grids[name])

    def _levels(self) -> list[tuple[str, FeatureGrid]]:
        return [(name, self.grid(name)) for name in self.grids]

    @classmethod
    def create(cls, cfg: MapConfig, lo: np.ndarray, hi: np.ndarray, seed: int) -> GridMap:
        return cls(lo, hi, GridSpec.from_config(cfg), seed)

    @classmethod
    def memory_bytes(cls, cfg: MapConfig, lo: np.ndarray, hi: np.ndarray) -> int:
        # Each table entry: float32 value, gradient and Adam's two moments. The
        # decoders are a few thousand weights; they do not count.
        spec = GridSpec.from_config(cfg)
        coarse = spec.voxel_m[0]
        # As the grids' own alignment (a box already on the lattice is not widened).
        top = np.ceil(np.asarray(hi) / coarse - 1e-9) * coarse
        extent = np.maximum(top - np.floor(np.asarray(lo) / coarse + 1e-9) * coarse, 0)
        total = 0
        for name, voxel, dim in zip(LEVELS, spec.voxel_m, spec.feature_dims, strict=True):
            channels = dim + (spec.color_dim if name == spec.color_level else 0)
            vertices = math.prod(round(float(e) / voxel) + 1 for e in extent)
            total += vertices * channels * 4 * 4
        return total

    # ----------------------------------------------------------------- state
    def describe(self) -> dict:
        """Plain description of every grid's placement, to rebuild the map from a checkpoint."""
        return {
            name: {
                "origin": g.origin.tolist(),
                "voxel_m": g.voxel_m,
                "dims": list(g.dims),
                "channels": g.channels,
            }
            for name, g in self._levels()
        }

    @classmethod
    def from_description(cls, cfg: MapConfig, description: dict) -> GridMap:
        """An uninitialised map shaped like ``description`` (load a state dict into it).

        The colour level is the one whose table has the colour channels (checkpoints
        before ``color_level`` existed kept colour on the fine level)."""
        spec, geometry = GridSpec.from_config(cfg), description
        dims = dict(zip(LEVELS, spec.feature_dims, strict=True))
        for name, g in geometry.items():
            if g["channels"] > dims[name]:
                spec = dataclasses.replace(spec, color_level=name)
        g = geometry["coarse"]
        lo = np.asarray(g["origin"])
        nmap = cls(lo, lo + np.asarray(g["dims"]) * g["voxel_m"], spec)
        for name, g in geometry.items():
            nmap.grids[name] = FeatureGrid(
                np.asarray(g["origin"]), g["voxel_m"], tuple(g["dims"]), g["channels"], 0.0
            )
        return nmap

    @staticmethod
    def summary(description: dict) -> str:
        g = description["coarse"]
        lo = np.asarray(g["origin"])
        hi = lo + np.asarray(g["dims"]) * g["voxel_m"]
        levels = ", ".join(
            f"{k} {v['voxel_m']:g} m x {v['channels']} ch" for k, v in description.items()
        )
        corners = " .. ".join("(" + ", ".join(f"{x:.2f}" for x in c) + ")" for c in (lo, hi))
        return f"{levels} over {corners} m"

    # ----------------------------------------------------------------- extent
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid("coarse")
        return g.origin.copy(), g.origin + g.extent_m

    def contains(self, points: torch.Tensor) -> torch.Tensor:
        return self.grid("coarse").contains(points)

    def grow_to(
        self, lo: np.ndarray, hi: np.ndarray, generator: torch.Generator | None = None
    ) -> bool:
        """Extend every grid to cover [lo, hi]; True if anything grew.

        The new box is aligned to the coarse lattice; features already learnt are
        kept in place, new ones drawn from ``generator``.
        """
        cur_lo, cur_hi = self.bounds
        if np.all(lo >= cur_lo) and np.all(hi <= cur_hi):
            return False
        coarse = self.spec.voxel_m[0]
        lo = np.floor(np.minimum(lo, cur_lo) / coarse) * coarse
        hi = np.ceil(np.maximum(hi, cur_hi) / coarse) * coarse
        for name in LEVELS:
            self.grids[name] = self.grid(name).grown(lo, hi, generator)
        return True

    # ----------------------------------------------------------------- queries
    def geometry_logits(
        self,
        points: torch.Tensor,
        levels: tuple[str, ...] = LEVELS,
        color_level_features: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(N,) summed occupancy logits at world points (N, 3) inside the box.

        ``color_level_features``: the colour level's gathered geometry features (its
        table rows, or their first ``feature_dims`` columns), if read already.
        """
        logit = torch.zeros(points.shape[0], dtype=points.dtype)
        dims = dict(zip(LEVELS, self.spec.feature_dims, strict=True))
        for name in levels:
            if name == self.spec.color_level and color_level_features is not None:
                feat = color_level_features
            else:
                grid = self.grid(name)
                idx, w = grid.corners(points)
                feat = interpolate(grid.table, idx, w)
            if feat.shape[1] != dims[name]:  # the table's colour channels follow
                feat = feat[:, : dims[name]]
            logit = logit + self.geo_decoders[name](feat).squeeze(-1)
        return logit

    def query(
        self, points: torch.Tensor, detail: Detail = None, with_color: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Summed occupancy logits (N,) of the levels in ``detail`` (None: all) and
        colours (N, 3) in [0, 1] (or None) at points (N, 3)."""
        levels = LEVELS if detail is None else detail
        if not with_color:
            return self.geometry_logits(points, levels), None
        # That level's geometry and the colour in one gather, split rather than sliced
        # twice: the split's backward writes both halves' gradients into one new tensor,
        # where two slices each zero a full-width one and a third adds them: a mapping
        # step 0.8-1.2 ms faster (fr1/rpy first 200 and from 600, synthetic loop and
        # hand-held room; the same map bit for bit).
        level = self.spec.color_level
        grid = self.grid(level)
        idx, w = grid.corners(points)
        shared = interpolate(grid.table, idx, w)
        geo_dim = self.spec.feature_dims[LEVELS.index(level)]
        geo, color = shared.split([geo_dim, shared.shape[1] - geo_dim], dim=1)
        logit = self.geometry_logits(points, levels, geo)
        return logit, torch.sigmoid(self.color_decoder(color))

    def to_occupancy(self, field: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(field)

    # ------------------------------------------------------------ optimisation
    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        return {
            "features": [g.table for _, g in self._levels()],
            "decoders": [p for n, p in self.named_parameters() if not n.startswith("grids.")],
        }

    def schedule(self, iterations: int, first: bool) -> list[tuple[Detail, bool]]:
        """Later rounds: every level with colour. The first: geometry coarse to fine
        (the coarse level for 15% of the steps, + mid to 35%, + fine to 65%), then
        everything with colour (NICE-SLAM's order)."""
        if not first:
            return [(LEVELS, True)] * iterations
        a, b, c = int(0.15 * iterations), int(0.35 * iterations), int(0.65 * iterations)
        return (
            [(("coarse",), False)] * a
            + [(("coarse", "mid"), False)] * (b - a)
            + [(LEVELS, False)] * (c - b)
            + [(LEVELS, True)] * (iterations - c)
        )
