"""The renderer against exact geometry."""

import numpy as np
import pytest

from nidtools.camera import PinholeCamera
from nidtools.config import SynthConfig
from nidtools.synth.primitives import Box, Capsule, Sphere
from nidtools.synth.render import Renderer
from nidtools.synth.scene import Actor, Scene, _look_at, build_scene
from nidtools.synth.textures import make_texture

CAM = PinholeCamera(64, 48, 40.0, 40.0, 31.5, 23.5)


def _empty_room(actors=()):
    rng = np.random.default_rng(0)
    tex = [make_texture(rng, "wall", 64, 1.0)]
    room = Box([0, 0, 1.5], [3.0, 3.0, 1.5], inside=True, name="room")  # x, y in [-3, 3]
    return Scene([room], tex, list(actors), (0,) * 6)


def _pixel_rays(T):
    u, v = np.meshgrid(np.arange(CAM.width), np.arange(CAM.height))
    d_cam = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones(u.shape)], -1)
    return d_cam, d_cam @ T[:3, :3].T


def test_depth_of_a_wall_and_the_floor_is_exact():
    eye = np.array([0.0, 0.0, 1.3])
    T = _look_at(eye, eye + [1, 0, 0], 0.0)  # looking along +x at the wall x = 3
    out = Renderer(_empty_room(), CAM).render(T, 0.0)
    _, d_world = _pixel_rays(T)
    # Expected z-depth of each pixel from each plane it can hit: the nearest wins.
    with np.errstate(divide="ignore"):
        t_wall = np.where(d_world[..., 0] > 0, (3.0 - eye[0]) / d_world[..., 0], np.inf)
        t_floor = np.where(d_world[..., 2] < 0, -eye[2] / d_world[..., 2], np.inf)
        t_ceil = np.where(d_world[..., 2] > 0, (3.0 - eye[2]) / d_world[..., 2], np.inf)
    expected = np.minimum(np.minimum(t_wall, t_floor), t_ceil)  # d_cam has z = 1: t is z-depth
    np.testing.assert_allclose(out.depth_m, expected, rtol=1e-5)
    # A fronto-parallel wall has the same z-depth everywhere it is seen.
    wall = t_wall <= np.minimum(t_floor, t_ceil)
    assert wall.sum() > 100
    np.testing.assert_allclose(out.depth_m[wall], 3.0, atol=1e-5)
    assert not out.dynamic_mask.any()


def test_the_mask_is_the_actors_projection():
    actor = Actor(np.array([1.5, 0.2, 0.0]), np.array([1.5, 0.2, 0.0]), 0.0, 1.75, 0.22, 0.0, 0, 0)
    eye = np.array([0.0, 0.0, 1.2])
    T = _look_at(eye, eye + [1, 0, 0], np.deg2rad(5))
    out = Renderer(_empty_room([actor]), CAM).render(T, 0.0)
    _, d = _pixel_rays(T)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    body, head = actor.shapes(0.0)
    # Independent geometry: a ray meets a sphere when it passes within r of its centre,
    # a capsule when it passes within r of its segment (closest approach of two lines).
    oc = head.center - eye
    along = d @ oc
    hit_head = (along > 0) & (np.sum(oc * oc) - along**2 < head.r**2)
    a, b = body.a - eye, body.b - eye
    seg = (b - a) / np.linalg.norm(b - a)
    s_grid = np.linspace(0, 1, 400)
    pts = a + s_grid[:, None] * (b - a)  # dense points on the segment
    proj = np.einsum("hwk,sk->hws", d, pts)
    dist2 = np.sum(pts * pts, axis=1)[None, None] - proj**2
    hit_body = ((dist2 < body.r**2) & (proj > 0)).any(axis=-1)
    expected = hit_head | hit_body
    assert expected.sum() > 100
    # Pixels whose rays graze the surface may differ by the segment sampling; none else.
    assert np.count_nonzero(out.dynamic_mask != expected) <= 0.01 * expected.sum()
    assert seg[2] == pytest.approx(1.0)
    # The colour comes from the actor exactly where the mask says.
    static = Renderer(_empty_room(), CAM).render(T, 0.0)
    changed = np.any(np.abs(out.color - static.color) > 1e-6, axis=-1)
    np.testing.assert_array_equal(changed, out.dynamic_mask)


def test_box_capsule_and_sphere_hits_lie_on_their_surfaces():
    rng = np.random.default_rng(1)
    o = np.array([0.0, 0.0, 0.0])
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    box = Box([2.0, 0.5, 0.3], [0.5, 0.7, 0.4], yaw=0.4)
    hit = box.intersect(o, d)
    p = d[np.isfinite(hit.t)] * hit.t[np.isfinite(hit.t), None]
    local = (p - box.center) @ box.R
    assert len(p) > 20
    np.testing.assert_allclose(np.max(np.abs(local) / box.half, axis=1), 1.0, atol=1e-9)
    sph = Sphere(np.array([0, 2.0, 0]), 0.5)
    hit = sph.intersect(o, d)
    ok = np.isfinite(hit.t)
    np.testing.assert_allclose(np.linalg.norm(d[ok] * hit.t[ok, None] - sph.center, axis=1), 0.5)
    cap = Capsule(np.array([0, 0, 1.5]), np.array([0, 0, 2.5]), 0.3)
    hit = cap.intersect(o, d)
    ok = np.isfinite(hit.t)
    q = d[ok] * hit.t[ok, None]
    s = np.clip((q[:, 2] - 1.5) / 1.0, 0, 1)
    axis_pt = np.stack([np.zeros_like(s), np.zeros_like(s), 1.5 + s], 1)
    np.testing.assert_allclose(np.linalg.norm(q - axis_pt, axis=1), 0.3, atol=1e-9)
    assert ok.sum() > 20


def test_scene_is_deterministic_and_static_part_ignores_actors():
    a = build_scene(SynthConfig(seed=3, actors=2))
    b = build_scene(SynthConfig(seed=3, actors=0))
    c = build_scene(SynthConfig(seed=4, actors=2))
    assert [x.center.tolist() for x in a.boxes] == [x.center.tolist() for x in b.boxes]
    np.testing.assert_array_equal(a.textures[0].image, b.textures[0].image)
    assert [x.center.tolist() for x in a.boxes] != [x.center.tolist() for x in c.boxes]
    assert len(a.actors) == 2 and not b.actors
