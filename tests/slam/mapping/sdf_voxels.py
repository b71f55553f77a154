"""A second map kind, written against the seam alone: a dense voxel grid of signed
distances and colours, no decoder, Co-SLAM's compositing and losses.

It lives here, outside ``nidtools``, and registers itself with one call: nothing else in
the library knows it, which is what ``test_map_seam.py`` proves (it tracks, maps,
checkpoints, resumes and meshes through the same ``run_slam`` and ``extract_mesh``).

* Field: trilinear interpolation of a (V, 4) table: the distance in units of
  ``truncation_m`` (1 = free space, the initial value) and three colour logits.
* Occupancy (what ``extract-mesh`` contours): ``sigmoid(-sdf / sharpness_m)``, 0.5 on
  the zero crossing.
* Compositing: bell-shaped weights around the zero crossing, ``o (1 - o)`` normalised
  along the ray (Co-SLAM's ``sigmoid(sdf/s) sigmoid(-sdf/s)``), not the grids'
  front-to-back occupancy product.
* Supervision: Co-SLAM's SDF losses on the samples: within the truncation band of the
  measured depth the distance is ``depth - z``; in front of it, ``truncation_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from nidtools.config import MapConfig, MappingConfig, Positive, RenderConfig
from nidtools.slam.mapping.maps import SceneMap, register_map_kind
from nidtools.slam.mapping.maps.feature_grid import FeatureGrid, interpolate

KIND = "sdf-voxels"


@dataclass
class SdfVoxelConfig(MapConfig):
    """``slam.map`` with ``kind: sdf-voxels``."""

    voxel_m: Positive = 0.05
    truncation_m: Positive = 0.08
    sharpness_m: Positive = 0.01
    """``s`` of the occupancy ``sigmoid(-sdf / s)`` and of the compositing weights."""
    sdf_weight: Positive = 1.0
    """Weight of the SDF losses (in units of ``truncation_m`` squared)."""


def _empty_table(n_vertices: int) -> torch.Tensor:
    table = torch.zeros(n_vertices, 4)
    table[:, 0] = 1.0  # free space: the distance is the truncation
    return table


class SdfVoxelMap(SceneMap):
    """Signed distances and colours on one dense voxel grid."""

    kind = KIND
    config_class = SdfVoxelConfig

    def __init__(self, cfg: SdfVoxelConfig, origin: np.ndarray, dims: tuple[int, int, int]):
        super().__init__()
        self.cfg = cfg
        self.grid = FeatureGrid(origin, cfg.voxel_m, dims, 4, 0.0)
        with torch.no_grad():
            self.grid.table.copy_(_empty_table(self.grid.table.shape[0]))

    @staticmethod
    def _lattice(cfg: SdfVoxelConfig, lo, hi) -> tuple[np.ndarray, tuple[int, int, int]]:
        v = cfg.voxel_m
        origin = np.floor(np.asarray(lo, dtype=np.float64) / v) * v
        top = np.ceil(np.asarray(hi, dtype=np.float64) / v) * v
        nx, ny, nz = (max(round(float(e) / v), 1) for e in top - origin)
        return origin, (nx, ny, nz)

    # ------------------------------------------------------------ construction
    @classmethod
    def create(cls, cfg, lo, hi, seed):
        return cls(cfg, *cls._lattice(cfg, lo, hi))

    @classmethod
    def memory_bytes(cls, cfg, lo, hi) -> int:
        _, dims = cls._lattice(cfg, lo, hi)
        return math.prod(d + 1 for d in dims) * 4 * 4 * 4  # value, gradient, Adam's two

    def describe(self) -> dict:
        return {"origin": self.grid.origin.tolist(), "dims": list(self.grid.dims)}

    @classmethod
    def from_description(cls, cfg, description):
        dims = description["dims"]
        return cls(cfg, np.asarray(description["origin"]), (dims[0], dims[1], dims[2]))

    @staticmethod
    def summary(description: dict) -> str:
        return f"SDF voxels, {' x '.join(str(d) for d in description['dims'])}"

    # ------------------------------------------------------------------ extent
    @property
    def bounds(self):
        lo = self.grid.origin.copy()
        return lo, lo + self.grid.extent_m

    def contains(self, points):
        return self.grid.contains(points)

    def grow_to(self, lo, hi, generator=None) -> bool:
        old_lo, old_hi = self.bounds
        lo, hi = np.minimum(lo, old_lo), np.maximum(hi, old_hi)
        origin, dims = self._lattice(self.cfg, lo, hi)
        if tuple(dims) == self.grid.dims and np.allclose(origin, self.grid.origin):
            return False
        new = FeatureGrid(origin, self.cfg.voxel_m, dims, 4, 0.0)
        shift = np.round((self.grid.origin - origin) / self.cfg.voxel_m).astype(int)
        with torch.no_grad():
            new.table.copy_(_empty_table(new.table.shape[0]))
            nz, ny, nx = new.vertex_dims[::-1]
            ox, oy, oz = shift
            dx, dy, dz = self.grid.vertex_dims
            view = new.table.view(nz, ny, nx, 4)
            view[oz : oz + dz, oy : oy + dy, ox : ox + dx] = self.grid.table.view(dz, dy, dx, 4)
        self.grid = new
        return True

    # ----------------------------------------------------------------- queries
    def query(self, points, detail=None, with_color=True):
        idx, w = self.grid.corners(points)
        feats = interpolate(self.grid.table, idx, w)
        sdf = self.cfg.truncation_m * feats[:, 0]
        return sdf, (torch.sigmoid(feats[:, 1:]) if with_color else None)

    def to_occupancy(self, field):
        return torch.sigmoid(-field / self.cfg.sharpness_m)

    def _sdf(self, occupancy: torch.Tensor) -> torch.Tensor:
        o = occupancy.clamp(1e-6, 1 - 1e-6)
        return -self.cfg.sharpness_m * torch.log(o / (1 - o))

    # ---------------------------------------------------------- how it renders
    def ray_weights(self, occupancy):
        bell = occupancy * (1 - occupancy)
        return bell / (bell.sum(dim=1, keepdim=True) + 1e-8)

    def geometry_loss(
        self,
        occupancy: torch.Tensor,
        z: torch.Tensor,
        depth: torch.Tensor,
        cfg: MappingConfig,
        render_cfg: RenderConfig,
    ) -> torch.Tensor:
        tr = self.cfg.truncation_m
        sdf = self._sdf(occupancy)
        target = depth[:, None] - z  # along the ray, in z-depth
        band = target.abs() < tr
        front = target >= tr
        l_band = ((sdf - target)[band] ** 2).sum() / band.sum().clamp(min=1)
        l_front = ((sdf - tr)[front] ** 2).sum() / front.sum().clamp(min=1)
        return self.cfg.sdf_weight * (l_band + l_front) / tr**2

    def param_groups(self):
        return {"features": [self.grid.table], "decoders": []}


register_map_kind(KIND, f"{__name__}:SdfVoxelMap")
