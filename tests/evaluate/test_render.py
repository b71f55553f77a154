"""The z-buffer rasteriser against analytic depth."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nidtools.evaluate.render import render_depth
from tests.helpers.meshes import CAMERA, plane, sphere

K, W, H = CAMERA.K, CAMERA.width, CAMERA.height


def _rays():
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    return (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]


def test_fronto_parallel_square():
    sq = plane(1.0, 1.0, z=2.0, edge=0.1)  # spans u in [24.5, 74.5], v in [14.5, 64.5]
    d = render_depth(sq.vertices, sq.faces, np.eye(4), K, W, H)
    assert d.dtype == np.float32 and d.shape == (H, W)
    covered = d > 0
    assert covered.sum() == 50 * 50
    assert covered[15:65, 25:75].all()
    np.testing.assert_allclose(d[covered], 2.0, rtol=1e-7)


def test_tilted_plane_is_perspective_correct():
    n = np.array([0.3, -0.4, 1.0])
    n /= np.linalg.norm(n)
    big = plane(8.0, 8.0, edge=0.5)
    R = trimesh.geometry.align_vectors([0, 0, 1], n)[:3, :3]
    verts = big.vertices @ R.T + n * 2.5  # the plane n . p = 2.5
    d = render_depth(verts, big.faces, np.eye(4), K, W, H)
    x, y = _rays()
    expected = 2.5 / (n[0] * x + n[1] * y + n[2])
    assert (d > 0).all()
    np.testing.assert_allclose(d, expected, rtol=1e-6)


def test_sphere_against_ray_casting():
    r, c = 0.5, np.array([0.1, -0.05, 2.0])
    s = sphere(r, 5)
    T = np.eye(4)
    T[:3, 3] = [0.3, 0.2, -0.5]  # the camera is off the origin, the mesh stays put
    d = render_depth(s.vertices + c, s.faces, T, K, W, H)
    x, y = _rays()
    ray = np.stack([x, y, np.ones_like(x)], -1)
    oc = T[:3, 3] - c
    a = np.sum(ray * ray, -1)
    b = 2 * ray @ oc
    disc = b * b - 4 * a * (oc @ oc - r * r)
    hit = disc > 0
    z = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a), 0)  # z = depth: ray_z = 1
    both = hit & (d > 0)
    assert both.sum() > 0.97 * hit.sum() and both.sum() > 0.97 * (d > 0).sum()
    # Away from the silhouette the facets (inscribed: a bit farther) are within 0.3 mm.
    normal = (T[:3, 3] + z[..., None] * ray - c) / r
    facing = np.abs(np.sum(normal * ray, -1)) / np.sqrt(a) > 0.5
    np.testing.assert_allclose(d[both & facing], z[both & facing], atol=3e-4)
    np.testing.assert_allclose(d[both], z[both], atol=3e-3)


def test_nearest_surface_wins_and_near_plane_clips():
    near = plane(0.4, 0.4, z=1.0, edge=0.4)
    far = plane(3.0, 3.0, z=3.0, edge=3.0)
    # A floor 1 m below the camera made of two huge triangles reaching behind it.
    floor = np.array([[-50, 1, -50], [50, 1, -50], [50, 1, 50], [-50, 1, 50.0]])
    verts = np.concatenate([near.vertices, far.vertices, floor])
    faces = np.concatenate([near.faces, far.faces + len(near.vertices), [[0, 1, 2], [0, 2, 3]]])
    faces[-2:] += len(near.vertices) + len(far.vertices)
    d = render_depth(verts, faces, np.eye(4), K, W, H)
    assert d[39, 49] == pytest.approx(1.0)  # the small near square hides the far one
    assert d[5, 5] == pytest.approx(3.0)
    rows = np.arange(H)
    below = rows > K[1, 2] + 0.5
    floor_depth = K[1, 1] / (rows[below] - K[1, 2])  # y = 1 at depth z: v = cy + fy / z
    col = d[below, 2]
    visible = floor_depth < 3.0
    np.testing.assert_allclose(col[visible], floor_depth[visible], rtol=1e-6)


def test_nothing_in_view():
    sq = plane(1.0, 1.0, z=-2.0)
    assert not render_depth(sq.vertices, sq.faces, np.eye(4), K, W, H).any()
