"""SE(3) in torch, trilinear grids, and the renderer against known answers."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from nidtools.config import MapConfig
from nidtools.geometry import se3_exp as se3_exp_np
from nidtools.geometry import se3_exp_torch as se3_exp
from nidtools.geometry import se3_log
from nidtools.slam.mapping.maps import build_map, restore_map
from nidtools.slam.mapping.maps.feature_grid import FeatureGrid, interpolate
from nidtools.slam.mapping.maps.grids import GridMap, GridMapConfig
from nidtools.slam.mapping.render import RayBatch, render, sample_depths


def test_torch_se3_matches_numpy_and_log_inverts_it():
    xi = torch.randn(20, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    T = se3_exp(xi).numpy()
    for k in range(20):
        np.testing.assert_allclose(T[k], se3_exp_np(xi[k].numpy()), atol=1e-12)
        np.testing.assert_allclose(se3_log(T[k]), xi[k].numpy(), atol=1e-9)


def test_torch_se3_gradient_at_zero_is_the_generator():
    xi = torch.zeros(1, 6, dtype=torch.float64, requires_grad=True)
    p = torch.tensor([1.0, 2.0, 3.0, 1.0], dtype=torch.float64)
    (se3_exp(xi)[0] @ p)[:3].sum().backward()
    # d(rho + phi x p)/dxi summed over x, y, z: (1, 1, 1) and p x (1, 1, 1).
    np.testing.assert_allclose(xi.grad[0].numpy(), [1, 1, 1, -1, 2, -1])


def test_interpolation_equals_grid_sample_and_gradients_check():
    g = FeatureGrid(np.array([0.5, -1.0, 2.0]), 0.1, (5, 6, 7), 4)
    pts = torch.rand(300, 3) * torch.tensor([0.5, 0.6, 0.7]) + torch.tensor([0.5, -1.0, 2.0])
    idx, w = g.corners(pts)
    vol = g.table.detach().view(8, 7, 6, 4).permute(3, 0, 1, 2)[None]  # (1, C, z, y, x)
    grid = (pts - torch.tensor([0.5, -1.0, 2.0])) / torch.tensor([0.5, 0.6, 0.7]) * 2 - 1
    ref = F.grid_sample(vol, grid[None, :, None, None, :], align_corners=True).view(4, -1).T
    torch.testing.assert_close(interpolate(g.table, idx, w), ref, atol=1e-6, rtol=1e-5)
    table = torch.randn(30, 3, dtype=torch.float64, requires_grad=True)
    i = torch.randint(0, 30, (7, 8))
    ww = torch.rand(7, 8, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(interpolate, (table, i, ww))


def test_growing_keeps_features_at_their_world_positions():
    g = FeatureGrid(np.zeros(3), 0.25, (4, 4, 4), 2)
    pts = torch.rand(50, 3)
    before = interpolate(g.table, *g.corners(pts)).detach()
    big = g.grown(np.array([-0.6, -0.3, 0.0]), np.array([1.6, 1.0, 2.2]))
    assert np.all(big.origin <= 0) and np.allclose(big.origin / 0.25, np.round(big.origin / 0.25))
    after = interpolate(big.table, *big.corners(pts)).detach()
    torch.testing.assert_close(after, before)


def _step_map(z_wall: float) -> GridMap:
    """A map whose occupancy is a sharp step: empty before x = z_wall, solid after."""
    nmap = GridMap.create(MapConfig(), np.array([-1.0, -1.0, -1.0]), np.array([5.0, 1.0, 1.0]), 0)

    def query(points, levels=None, with_color=True):
        logit = 2000.0 * (points[:, 0] - z_wall)  # a 0.5 -> 1 transition in ~1 mm
        rgb = torch.full((len(points), 3), 0.25) if with_color else None
        return logit, rgb

    nmap.query = query
    return nmap


def test_render_of_a_known_step_gives_its_depth_and_colour():
    nmap = _step_map(2.0)
    R = 50
    dirs = torch.zeros(R, 3)
    dirs[:, 0] = 1.0  # rays along +x: depth = x
    dirs[:, 1] = torch.linspace(-0.2, 0.2, R)
    rays = RayBatch(torch.zeros(R, 3), dirs)
    z = sample_depths(torch.full((R,), 2.0), 0.05, 4.0, 32, 16, 0.05, None)
    out = render(nmap, rays, z)
    # The first sample past the step carries the weight: within one sample spacing.
    torch.testing.assert_close(out.depth, torch.full((R,), 2.0), atol=0.007, rtol=0)
    torch.testing.assert_close(out.color, torch.full((R, 3), 0.25), atol=1e-3, rtol=0)
    assert (out.acc > 0.99).all() and (out.depth_var < 1e-3).all()


def test_samples_outside_the_map_count_as_empty():
    nmap = _step_map(10.0)  # the wall lies outside the box (x <= 5)
    rays = RayBatch(torch.zeros(4, 3), torch.tensor([[1.0, 0, 0]] * 4))
    z = sample_depths(torch.zeros(4), 0.05, 12.0, 32, 16, 0.05, None)
    out = render(nmap, rays, z)
    assert torch.all(out.acc < 1e-6)


def test_surface_samples_sit_around_the_depth():
    depth = torch.tensor([1.0, 0.0, 3.0])
    far = torch.where(depth > 0, depth * 1.2, torch.tensor(5.0))
    z = sample_depths(depth, 0.1, far, 8, 5, 0.05, torch.Generator().manual_seed(0))
    assert z.shape == (3, 13) and torch.all(z[:, 1:] >= z[:, :-1])
    near_1 = ((z[0] - 1.0).abs() <= 0.05 + 1e-6).sum()
    assert near_1 >= 5
    assert (z[1] >= 0.1 - 1e-6).all()  # no depth: all samples stratified


@pytest.mark.parametrize("dims", [(8, 16, 16)])
def test_map_geometry_round_trip(dims):
    cfg = GridMapConfig(feature_dims=list(dims))
    nmap = build_map(cfg, np.array([-1.0, -2.0, 0.0]), np.array([2.0, 1.0, 1.5]), seed=0)
    nmap.grow_to(np.array([-2.0, -2.0, 0.0]), np.array([2.0, 3.0, 1.5]))
    copy = restore_map(cfg, nmap.describe(), nmap.state_dict())
    pts = torch.rand(100, 3) * 3 - 1
    with torch.no_grad():
        torch.testing.assert_close(copy.occupancy(pts), nmap.occupancy(pts))


def test_growth_draws_new_features_from_the_generator_it_is_given():
    g = FeatureGrid(np.zeros(3), 0.25, (4, 4, 4), 2, generator=torch.Generator().manual_seed(0))
    lo, hi = np.array([-0.5, 0.0, 0.0]), np.array([1.0, 1.0, 1.5])
    a = g.grown(lo, hi, torch.Generator().manual_seed(7)).table
    torch.rand(5)  # whatever else draws from torch's global generator
    b = g.grown(lo, hi, torch.Generator().manual_seed(7)).table
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_a_map_with_colour_on_the_fine_level_loads_and_queries_as_it_was_made():
    """Checkpoints from before slam.map.color_level kept colour on the fine level."""
    old = GridMap.create(GridMapConfig(color_level="fine"), np.zeros(3), np.full(3, 1.28), seed=3)
    assert old.grids["fine"].channels == 32 and old.grids["mid"].channels == 16
    new = restore_map(MapConfig(), old.describe(), old.state_dict())  # today's default: mid
    pts = torch.rand(100, 3) * 1.28
    for a, b in zip(old.query(pts), new.query(pts), strict=True):
        torch.testing.assert_close(a, b)
