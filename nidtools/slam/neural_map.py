"""The scene representation (paper, Method C; NICE-SLAM's grids, decoders trained online).

* Geometry: feature grids at three resolutions (coarse, mid, fine). Each level has
  its own small MLP decoder ``f^l`` that maps the interpolated feature to an
  occupancy logit; the logits are summed over the active levels and squashed,
  ``o(x) = sigmoid(sum_l f^l(G^l(x)))`` (the paper's eq. 1 sums occupancies; summing
  logits keeps ``o`` in [0, 1], as NICE-SLAM's mid + fine levels do).
* Colour: a grid at the fine resolution and a decoder ``g``, ``c(x) = sigmoid(g(C(x)))``
  (eq. 2). It shares the fine level's corner indices, so the fine geometry and the
  colour features are read by one fused gather.

Decoders see features only (no positional input), as NICE-SLAM's do; no pretrained
weights exist here, so everything is trained online from the first frame.

All grids share one origin on the coarse lattice and voxel sizes that divide each
other, so growing the map keeps every level aligned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from nidtools.slam.grid import FeatureGrid, interpolate

LEVELS = ("coarse", "mid", "fine")


@dataclass(frozen=True)
class MapSpec:
    """Shape of the representation (the ``slam.map`` config section, resolved)."""

    voxel_m: tuple[float, float, float] = (0.64, 0.16, 0.08)
    """Voxel edge of the coarse, mid and fine geometry grids (metres)."""
    feature_dims: tuple[int, int, int] = (8, 16, 16)
    color_dim: int = 16
    hidden: int = 32


def _mlp(n_in: int, hidden: int, n_out: int, generator: torch.Generator) -> nn.Sequential:
    mlp = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, n_out))
    with torch.no_grad():  # seeded init, so deterministic runs do not depend on global RNG
        for layer in mlp:
            if isinstance(layer, nn.Linear):
                bound = 1 / math.sqrt(layer.in_features)
                layer.weight.uniform_(-bound, bound, generator=generator)
                layer.bias.uniform_(-bound, bound, generator=generator)
    return mlp


class NeuralMap(nn.Module):
    """Feature grids and decoders over an axis-aligned world box.

    Args:
        lo, hi: (3,) world corners the map must cover, metres.
        spec: resolutions and sizes.
        seed: initialisation seed.
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, spec: MapSpec, seed: int = 0):
        super().__init__()
        self.spec = spec
        gen = torch.Generator().manual_seed(seed)
        coarse = spec.voxel_m[0]
        origin = np.floor(np.asarray(lo, dtype=np.float64) / coarse) * coarse
        top = np.ceil(np.asarray(hi, dtype=np.float64) / coarse) * coarse
        self.grids = nn.ModuleDict()
        for name, voxel, dim in zip(LEVELS, spec.voxel_m, spec.feature_dims, strict=True):
            channels = dim + (spec.color_dim if name == "fine" else 0)
            dims = tuple(round(float(v)) for v in (top - origin) / voxel)
            self.grids[name] = FeatureGrid(origin, voxel, dims, channels, 0.01, gen)
        self.geo_decoders = nn.ModuleDict(
            {
                name: _mlp(dim, spec.hidden, 1, gen)
                for name, dim in zip(LEVELS, spec.feature_dims, strict=True)
            }
        )
        self.color_decoder = _mlp(spec.color_dim, spec.hidden, 3, gen)
        # A prior towards empty space: an untrained map renders nothing, not a wall.
        with torch.no_grad():
            self.geo_decoders["coarse"][-1].bias.fill_(-3.0)

    # ----------------------------------------------------------------- state
    def geometry(self) -> dict:
        """Plain description of every grid's placement, to rebuild the map from a checkpoint."""
        return {
            name: {
                "origin": g.origin.tolist(),
                "voxel_m": g.voxel_m,
                "dims": list(g.dims),
                "channels": g.channels,
            }
            for name, g in self.grids.items()
        }

    @classmethod
    def from_geometry(cls, spec: MapSpec, geometry: dict) -> NeuralMap:
        """An uninitialised map shaped like ``geometry`` (load a state dict into it)."""
        g = geometry["coarse"]
        lo = np.asarray(g["origin"])
        nmap = cls(lo, lo + np.asarray(g["dims"]) * g["voxel_m"], spec)
        for name, g in geometry.items():
            nmap.grids[name] = FeatureGrid(
                np.asarray(g["origin"]), g["voxel_m"], tuple(g["dims"]), g["channels"], 0.0
            )
        return nmap

    # ----------------------------------------------------------------- extent
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.grids["coarse"]
        return g.origin.copy(), g.origin + g.extent_m

    def contains(self, points: torch.Tensor) -> torch.Tensor:
        """(N,) bool: points inside the map's box."""
        return self.grids["coarse"].contains(points)

    def grow_to(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Extend every grid to cover [lo, hi]; True if anything grew.

        The new box is aligned to the coarse lattice; features already learnt are
        kept in place. Optimisers holding the old tables must be rebuilt.
        """
        cur_lo, cur_hi = self.bounds
        if np.all(lo >= cur_lo) and np.all(hi <= cur_hi):
            return False
        coarse = self.spec.voxel_m[0]
        lo = np.floor(np.minimum(lo, cur_lo) / coarse) * coarse
        hi = np.ceil(np.maximum(hi, cur_hi) / coarse) * coarse
        for name in LEVELS:
            self.grids[name] = self.grids[name].grown(lo, hi)
        return True

    # ----------------------------------------------------------------- queries
    def geometry_logits(
        self,
        points: torch.Tensor,
        levels: tuple[str, ...] = LEVELS,
        fine_features: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(N,) summed occupancy logits at world points (N, 3) inside the box."""
        logit = torch.zeros(points.shape[0], dtype=points.dtype)
        for name in levels:
            grid = self.grids[name]
            if name == "fine" and fine_features is not None:
                feat = fine_features[:, : self.spec.feature_dims[2]]
            else:
                idx, w = grid.corners(points)
                feat = interpolate(grid.table, idx, w)
                if name == "fine":
                    feat = feat[:, : self.spec.feature_dims[2]]
            logit = logit + self.geo_decoders[name](feat).squeeze(-1)
        return logit

    def query(
        self, points: torch.Tensor, levels: tuple[str, ...] = LEVELS, with_color: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Occupancy logits (N,) and colours (N, 3) in [0, 1] (or None) at points (N, 3)."""
        fine = None
        if "fine" in levels or with_color:
            grid = self.grids["fine"]
            idx, w = grid.corners(points)
            fine = interpolate(grid.table, idx, w)  # geometry and colour in one gather
        logit = self.geometry_logits(points, levels, fine)
        rgb = None
        if with_color:
            rgb = torch.sigmoid(self.color_decoder(fine[:, self.spec.feature_dims[2] :]))
        return logit, rgb

    def occupancy(self, points: torch.Tensor, levels: tuple[str, ...] = LEVELS) -> torch.Tensor:
        """(N,) occupancy in [0, 1]; 0 outside the box."""
        inside = self.contains(points)
        out = torch.zeros(points.shape[0], dtype=points.dtype)
        if inside.any():
            out[inside] = torch.sigmoid(self.geometry_logits(points[inside], levels))
        return out
