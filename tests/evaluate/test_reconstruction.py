"""NICE-SLAM's reconstruction metrics on meshes with a known answer, culling and Depth L1."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nidtools.config import EvaluateConfig
from nidtools.errors import ArtifactError, EvaluationError
from nidtools.evaluate import evaluate_reconstruction
from nidtools.evaluate.reconstruction import cull_mesh, frustum_visibility
from tests.helpers.meshes import CAMERA, looking_down, plane, sphere, upper_half

MM = 0.1  # 1 mm in the cm the metrics are reported in


def _files(tmp_path, rec, gt):
    rec.export(tmp_path / "rec.ply")
    gt.export(tmp_path / "gt.ply")
    return tmp_path / "rec.ply", tmp_path / "gt.ply"


def test_plane_against_the_same_plane_two_cm_away(tmp_path):
    rec, gt = _files(tmp_path, plane(z=0.02), plane())
    r = evaluate_reconstruction(rec, gt, EvaluateConfig())
    assert r.samples == 200000 and not r.culled
    assert r.accuracy_cm == pytest.approx(2.0, abs=MM)
    assert r.completion_cm == pytest.approx(2.0, abs=MM)
    assert r.completion_ratio_pct == 100.0
    far = evaluate_reconstruction(*_files(tmp_path, plane(z=0.06), plane()), EvaluateConfig())
    assert far.accuracy_cm == pytest.approx(6.0, abs=MM) and far.completion_ratio_pct == 0.0


def test_half_sphere_against_the_sphere(tmp_path):
    """Completion: half the samples are on the reconstruction, the rest at a known chord.

    A point at latitude a below the equator is 2 r sin(a / 2) from the rim; averaged by
    area over the lower half that is r (4 (sqrt 2 - 1) / 3), and half of all samples
    are there. Within 5 cm of the rim: the band a < 2 asin(0.05 / 2 r).
    """
    r = 0.1
    full = sphere(r)
    rec, gt = _files(tmp_path, upper_half(full), full)
    res = evaluate_reconstruction(rec, gt, EvaluateConfig())
    assert res.accuracy_cm == pytest.approx(0.0, abs=MM)
    assert res.completion_cm == pytest.approx(100 * r * 2 * (np.sqrt(2) - 1) / 3, abs=MM)
    band = np.sin(2 * np.arcsin(0.05 / (2 * r)))
    assert res.completion_ratio_pct == pytest.approx(100 * (0.5 + 0.5 * band), abs=0.5)
    # The other way round the missing half is the reconstruction's extra surface.
    swapped = evaluate_reconstruction(gt, rec, EvaluateConfig())
    assert swapped.accuracy_cm == pytest.approx(res.completion_cm, abs=MM)
    assert swapped.completion_cm == pytest.approx(0.0, abs=MM)


def test_same_seed_same_numbers(tmp_path):
    rec, gt = _files(tmp_path, sphere(0.1, 3), plane(0.3, 0.3))
    a = evaluate_reconstruction(rec, gt, EvaluateConfig(samples=2000, seed=5))
    b = evaluate_reconstruction(rec, gt, EvaluateConfig(samples=2000, seed=5))
    c = evaluate_reconstruction(rec, gt, EvaluateConfig(samples=2000, seed=6))
    assert a == b and a.accuracy_cm != c.accuracy_cm


def test_culling_keeps_what_the_cameras_see(tmp_path):
    """A camera 1 m above a 2 m x 2 m floor sees 1 m x 0.8 m of it (a fifth)."""
    rec, gt = _files(tmp_path, plane(2.0, 2.0, z=0.02), plane(1.0, 0.8))
    poses = looking_down(1.0)[None]
    culled = evaluate_reconstruction(rec, gt, EvaluateConfig(), poses, CAMERA)
    assert culled.culled and culled.cull_views == 1
    assert culled.kept_face_share == pytest.approx(0.2, abs=0.01)
    assert culled.accuracy_cm == pytest.approx(2.0, abs=MM)
    assert culled.completion_ratio_pct == 100.0
    whole = evaluate_reconstruction(rec, gt, EvaluateConfig(cull=False), poses, CAMERA)
    assert not whole.culled and whole.accuracy_cm > 20


def test_frustum_test_and_face_rules():
    T = looking_down(1.0)[None]
    z = 0.0
    pts = np.array(
        [[0, 0, z], [0.49, 0.39, z], [0.51, 0, z], [0, 0.41, z], [0, 0, 2.0], [0, 0, 0.5]]
    )
    seen = frustum_visibility(pts, T, CAMERA.K, CAMERA.width, CAMERA.height)
    assert seen.tolist() == [True, True, False, False, False, True]
    near_far = frustum_visibility(pts, T, CAMERA.K, 100, 80, near_m=0.6, far_m=0.9)
    assert near_far.tolist() == [False] * 5 + [False]
    tri = trimesh.Trimesh(pts[[0, 2, 3]], [[0, 1, 2]], process=False)  # one vertex seen
    assert cull_mesh(tri, T, CAMERA.K, 100, 80, rule="any")[1] == 1.0
    with pytest.raises(EvaluationError, match="culling removed every face"):
        cull_mesh(tri, T, CAMERA.K, 100, 80, rule="all")


def test_depth_l1_of_a_plane_two_cm_nearer(tmp_path):
    rec, gt = _files(tmp_path, plane(2.0, 2.0, z=0.02), plane(2.0, 2.0))
    poses = np.stack([looking_down(1.0), looking_down(1.5)])
    cfg = EvaluateConfig(samples=20000, depth_l1_views=2)
    r = evaluate_reconstruction(rec, gt, cfg, poses, CAMERA)
    assert r.depth_l1_views == 2
    assert r.depth_l1_cm == pytest.approx(2.0, abs=1e-4)


def test_what_culling_and_depth_l1_need(tmp_path):
    rec, gt = _files(tmp_path, plane(), plane())
    with pytest.raises(EvaluationError, match="give --gt-traj"):
        evaluate_reconstruction(rec, gt, EvaluateConfig(depth_l1_views=3))
    with pytest.raises(EvaluationError, match="need intrinsics"):
        evaluate_reconstruction(rec, gt, EvaluateConfig(), looking_down(1.0)[None])


def test_bad_meshes(tmp_path):
    gt = tmp_path / "gt.ply"
    plane().export(gt)
    with pytest.raises(ArtifactError, match="does not exist"):
        evaluate_reconstruction(tmp_path / "none.ply", gt, EvaluateConfig())
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).normal(size=(50, 3))).export(cloud)
    with pytest.raises(ArtifactError, match="no faces"):
        evaluate_reconstruction(cloud, gt, EvaluateConfig())
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")
    with pytest.raises(ArtifactError, match=r"junk\.ply"):
        evaluate_reconstruction(junk, gt, EvaluateConfig())
