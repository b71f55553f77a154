"""Which pixels a mapping round learns from."""

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import MapConfig, MappingConfig, RenderConfig
from nidtools.slam.mapping.mapper import Mapper, MapSource, area_cdf
from nidtools.slam.mapping.maps import build_map


def _mapper() -> Mapper:
    cam = PinholeCamera(40, 30, 30.0, 30.0, 19.5, 14.5)
    nmap = build_map(MapConfig(), np.full(3, -1.0), np.full(3, 3.0), seed=0)
    return Mapper(nmap, cam, MappingConfig(), RenderConfig())


def _two_walls() -> tuple[np.ndarray, np.ndarray]:
    """Left half of the image at 1 m, right half at 2 m; a hole of invalid depth."""
    depth = np.ones((30, 40), np.float32)
    depth[:, 20:] = 2.0
    depth[:5, :5] = 0.0
    return np.zeros((30, 40, 3), np.uint8), depth


def test_area_sampling_spreads_rays_evenly_over_the_surface_seen():
    color, depth = _two_walls()
    valid = np.flatnonzero(depth.reshape(-1) > 0)
    src = MapSource(color, depth, valid, np.eye(4), cdf=area_cdf(depth, valid))
    _, _, d, _, _ = _mapper()._sample([src], 40000, np.random.default_rng(0))
    far = float((d.numpy() == 2.0).mean())
    # Pixels: 575 near, 600 far; weights 1 and 4: the far wall gets 2400/2975 of the rays.
    assert abs(far - 2400 / 2975) < 0.01
    assert np.all(d.numpy() > 0)  # never an invalid pixel


def test_uniform_sampling_draws_every_valid_pixel_alike():
    color, depth = _two_walls()
    valid = np.flatnonzero(depth.reshape(-1) > 0)
    src = MapSource(color, depth, valid, np.eye(4))
    _, _, d, _, _ = _mapper()._sample([src], 40000, np.random.default_rng(0))
    assert abs(float((d.numpy() == 2.0).mean()) - 600 / 1175) < 0.01
