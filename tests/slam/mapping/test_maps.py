"""The map seam: renderer, mapper, map server and extract-mesh see a map only through
SceneMap, so a representation that is not grids works with all of them."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml
from skimage.measure import marching_cubes
from torch import nn

import nidtools.slam.mapping.maps as maps
from nidtools.camera import PinholeCamera
from nidtools.config import (
    MapConfig,
    MappingConfig,
    RenderConfig,
    SlamConfig,
    config_from_yaml,
    config_to_yaml,
    resolve_config,
)
from nidtools.errors import ConfigError
from nidtools.mesh.extract import occupancy_volume
from nidtools.slam.mapping.map_server import MapServer, RoundRequest
from nidtools.slam.mapping.mapper import Mapper, MapSource
from nidtools.slam.mapping.maps import (
    MAP_KINDS,
    SceneMap,
    build_map,
    map_class,
    map_config,
    restore_map,
    with_map_config,
)
from nidtools.slam.mapping.maps.grids import GridMap, GridMapConfig
from nidtools.slam.mapping.render import RayBatch, render, sample_depths


class WallMap(SceneMap):
    """A plane z = ``z0`` (learnable) of one learnable colour, over a fixed box: an
    analytic occupancy logit ``sharpness * (z - z0)``."""

    kind = "wall"
    config_class = MapConfig  # no keys of its own

    def __init__(self, z0: float = 1.5, sharpness: float = 200.0):
        super().__init__()
        self.z0 = nn.Parameter(torch.tensor(z0))
        self.rgb_logit = nn.Parameter(torch.zeros(3))
        self.sharpness = sharpness
        self.lo, self.hi = np.array([-5.0, -5.0, 0.0]), np.array([5.0, 5.0, 5.0])

    @classmethod
    def create(cls, cfg, lo, hi, seed):
        return cls()

    @classmethod
    def memory_bytes(cls, cfg, lo, hi) -> int:
        return 4 * 4 * 4  # its four parameters, whatever the box

    def describe(self) -> dict:
        return {"sharpness": self.sharpness}

    @classmethod
    def from_description(cls, cfg, description):
        return cls(sharpness=description["sharpness"])

    @staticmethod
    def summary(description: dict) -> str:
        return f"a wall, sharpness {description['sharpness']}"

    @property
    def bounds(self):
        return self.lo.copy(), self.hi.copy()

    def contains(self, points):
        lo = torch.as_tensor(self.lo, dtype=points.dtype)
        hi = torch.as_tensor(self.hi, dtype=points.dtype)
        return ((points >= lo) & (points <= hi)).all(dim=1)

    def grow_to(self, lo, hi, generator=None) -> bool:
        return False

    def query(self, points, detail=None, with_color=True):
        field = self.sharpness * (points[:, 2] - self.z0)
        rgb = torch.sigmoid(self.rgb_logit).expand(len(points), 3) if with_color else None
        return field, rgb

    def to_occupancy(self, field):
        return torch.sigmoid(field)

    def param_groups(self):
        return {"features": [self.z0], "decoders": [self.rgb_logit]}


def test_the_renderer_composites_any_scene_map():
    wall = WallMap(z0=2.0)
    R = 20
    dirs = torch.zeros(R, 3)
    dirs[:, 2] = 1.0  # z-depth = distance along z
    dirs[:, 0] = torch.linspace(-0.3, 0.3, R)
    z = sample_depths(torch.full((R,), 2.0), 0.05, 4.0, 32, 16, 0.05, None)
    with torch.no_grad():
        out = render(wall, RayBatch(torch.zeros(R, 3), dirs), z)
    torch.testing.assert_close(out.depth, torch.full((R,), 2.0), atol=0.01, rtol=0)
    torch.testing.assert_close(out.color, torch.full((R, 3), 0.5), atol=1e-3, rtol=0)
    # Occupancy is 0 outside the box and the map's own inside it.
    pts = torch.tensor([[0.0, 0.0, 3.0], [0.0, 0.0, 9.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(wall.occupancy(pts), torch.tensor([1.0, 0.0, 0.0]))


def test_the_mapper_learns_any_scene_map_through_its_parameter_groups():
    """A wall measured at 2 m moves the map's wall there from 1.5 m, and the colour
    learns the measured grey."""
    cam = PinholeCamera(40, 30, 30.0, 30.0, 19.5, 14.5)
    wall = WallMap(z0=1.5, sharpness=20.0)
    cfg = MappingConfig(lr_grid=0.02, lr_decoder=0.05, free_space_weight=0.0)
    mapper = Mapper(wall, cam, cfg, RenderConfig())
    depth = np.full((30, 40), 2.0, np.float32)
    color = np.full((30, 40, 3), 200, np.uint8)
    src = MapSource(color, depth, np.flatnonzero(depth.reshape(-1) > 0), np.eye(4))
    stats = mapper.round(
        [src], 150, False, torch.Generator().manual_seed(0), np.random.default_rng(0)
    )
    assert stats.skipped_steps == 0
    # The wall renders at the measured depth (its soft edge sits a little behind it).
    assert 2.0 < float(wall.z0.detach()) < 2.1
    R = 8
    dirs = torch.zeros(R, 3)
    dirs[:, 2] = 1.0
    z = sample_depths(torch.full((R,), 2.0), 0.05, 2.4, 16, 16, 0.05, None)
    with torch.no_grad():
        out = render(wall, RayBatch(torch.zeros(R, 3), dirs), z)
    torch.testing.assert_close(out.depth, torch.full((R,), 2.0), atol=0.01, rtol=0)
    np.testing.assert_allclose(torch.sigmoid(wall.rgb_logit).detach(), 200 / 255, atol=0.03)


def test_maps_are_chosen_by_kind_and_rebuilt_from_their_description():
    # (A test's own kind may be registered too: tests/slam/mapping/sdf_voxels.py.)
    assert (
        map_class("grids") is GridMap
        and MAP_KINDS["grids"] == "nidtools.slam.mapping.maps.grids:GridMap"
    )
    cfg = MapConfig()
    nmap = build_map(cfg, np.zeros(3), np.ones(3), seed=0)
    assert isinstance(nmap, GridMap) and isinstance(nmap, SceneMap)
    copy = restore_map(cfg, nmap.describe(), nmap.state_dict())
    pts = torch.rand(50, 3)
    with torch.no_grad():
        torch.testing.assert_close(copy.occupancy(pts), nmap.occupancy(pts))
    assert "coarse 0.64 m" in GridMap.summary(nmap.describe())
    # The grids' first round is built coarse to fine; later rounds use everything.
    first = nmap.schedule(20, first=True)
    assert first[0] == (("coarse",), False) and first[-1] == (("coarse", "mid", "fine"), True)
    assert set(nmap.schedule(3, first=False)) == {(("coarse", "mid", "fine"), True)}


def test_grids_query_is_its_levels_decoded_and_summed():
    """The grids' query against the formula written out: logit = sum over levels of
    f^l(G^l(x)), colour = sigmoid(g(C(x))) with C the colour level's last channels; the
    values and every table's and decoder's gradient bit for bit (the colour level's one
    gather is split between its geometry and colour decoders)."""
    from nidtools.slam.mapping.maps.feature_grid import interpolate

    nmap = build_map(MapConfig(), np.zeros(3), np.array([1.3, 0.9, 1.1]), seed=2)
    pts = torch.rand(700, 3, generator=torch.Generator().manual_seed(0)) * 0.9
    weights = torch.rand(700, 4, generator=torch.Generator().manual_seed(1))

    def loss(logit, rgb):
        return (logit * weights[:, 0]).sum() + (rgb * weights[:, 1:]).sum()

    def by_hand():
        logit = torch.zeros(700)
        spec = nmap.spec
        for name, dim in zip(("coarse", "mid", "fine"), spec.feature_dims, strict=True):
            grid = nmap.grid(name)
            feat = interpolate(grid.table, *grid.corners(pts))
            logit = logit + nmap.geo_decoders[name](feat[:, :dim]).squeeze(-1)
            if name == spec.color_level:
                rgb = torch.sigmoid(nmap.color_decoder(feat[:, dim:]))
        return logit, rgb

    results = []
    for f in (lambda: nmap.query(pts), by_hand):
        nmap.zero_grad(set_to_none=True)
        logit, rgb = f()
        loss(logit, rgb).backward()
        results.append([logit.detach(), rgb.detach()] + [p.grad for p in nmap.parameters()])
    for got, want in zip(*results, strict=True):
        assert torch.equal(got, want)
    logit, rgb = nmap.query(pts, ("coarse", "mid"), with_color=False)
    assert rgb is None and logit.shape == (700,)


def test_an_unknown_map_kind_or_key_is_a_config_error():
    """The config module knows no kind: the slam stage resolves the section into the
    kind's config class, which checks every key of its own."""
    with pytest.raises(ConfigError, match=r"slam\.map\.kind: 'hashgrid' is not a map kind"):
        map_config(resolve_config(overrides=["slam.map.kind=hashgrid"]).slam.map)
    with pytest.raises(ConfigError, match=r"unknown config key 'slam\.map\.voxl_m'.*voxel_m"):
        map_config(resolve_config(overrides=["slam.map.voxl_m=0.1"]).slam.map)
    with pytest.raises(ConfigError, match=r"^slam\.map\.voxel_m\[1\] = .*must be in \(0, inf\)"):
        map_config(resolve_config(overrides=["slam.map.voxel_m=[0.64, 0, 0.08]"]).slam.map)
    resolved = map_config(resolve_config(overrides=["slam.map.hidden=8"]).slam.map)
    assert isinstance(resolved, GridMapConfig) and resolved.hidden == 8
    assert resolved.voxel_m == [0.64, 0.16, 0.08]  # the kind's defaults filled in
    # Stored configs hold the resolved section, and read back to the same.
    config = with_map_config(resolve_config(overrides=["slam.map.hidden=8"]))
    text = config_to_yaml(config)
    assert "voxel_m" in yaml.safe_load(text)["slam"]["map"]
    assert with_map_config(config_from_yaml(text)) == config


def test_the_map_server_and_mesh_extraction_take_any_registered_kind(monkeypatch):
    """A kind registered in MAP_KINDS is built, learnt, stored, restored and meshed by
    the same code as the grids."""
    monkeypatch.setitem(maps.MAP_KINDS, "wall", f"{__name__}:WallMap")
    cam = PinholeCamera(40, 30, 30.0, 30.0, 19.5, 14.5)
    cfg = SlamConfig(map=MapConfig(kind="wall"))
    server = MapServer(cam, cfg)
    server.create(np.zeros(3), np.ones(3))
    assert isinstance(server.nmap, WallMap)
    depth = np.full((30, 40), 2.0, np.float32)
    color = np.full((30, 40, 3), 200, np.uint8)
    server.round(RoundRequest([], (color, depth, np.eye(4)), iterations=20))
    z0 = float(server.nmap.z0.detach())
    assert z0 != 1.5  # it learnt
    copy = MapServer(cam, cfg)
    copy.load(server.state())
    assert isinstance(copy.nmap, WallMap) and float(copy.nmap.z0.detach()) == z0
    with torch.no_grad():
        vol, lo = occupancy_volume(copy.nmap, 0.05, 500_000)
    verts, _, _, _ = marching_cubes(vol, 0.5, spacing=(0.05,) * 3)
    # The wall's edge is sharper than the lattice: within half a voxel of z0.
    np.testing.assert_allclose(verts[:, 2] + lo[2], z0, atol=0.026)
