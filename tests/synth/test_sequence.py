"""`nid synth` outputs: TUM layout, ground truth, masks, background, mesh."""

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from nidtools.config import DatasetConfig, resolve_config
from nidtools.datasets import open_sequence
from nidtools.geometry import transform_points
from nidtools.synth import run_synth
from nidtools.synth.scene import camera_path
from nidtools.trajectory import read_tum_trajectory


def _synth(tmp_path, name="seq", **kw):
    overrides = [
        f"synth.{k}={v}" for k, v in {"frames": 6, "width": 96, "height": 72, **kw}.items()
    ]
    cfg = resolve_config(overrides=overrides)
    run_synth(tmp_path / name, cfg, progress=False)
    return tmp_path / name, cfg


@pytest.fixture(scope="module")
def clean_seq(tmp_path_factory):
    return _synth(
        tmp_path_factory.mktemp("synth"), noise="false", actor_distance_m="[1.0]", actors=1
    )


def test_ground_truth_round_trips_through_the_tum_reader(clean_seq):
    root, cfg = clean_seq
    seq = open_sequence(root, DatasetConfig(layout="tum", depth_scale=5000.0))
    assert (
        len(seq) == 6 and seq.camera.width == 96 and seq.camera.fx == pytest.approx(525 * 96 / 640)
    )
    expected = camera_path(cfg.synth, np.arange(6) / cfg.synth.fps)
    for frame, T in zip(seq, expected, strict=True):
        np.testing.assert_allclose(frame.T_world_cam, T, atol=1e-6)
    gt = read_tum_trajectory(root / "groundtruth.txt")
    assert len(gt) == 6


def test_masks_match_the_actors_and_background_is_the_scene_without_them(clean_seq):
    root, _ = clean_seq
    seq = open_sequence(root, DatasetConfig(layout="tum", depth_scale=5000.0))
    n_dyn = 0
    for frame in seq:
        mask = cv2.imread(str(root / "masks" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED) > 0
        static_rgb = cv2.imread(str(root / "static" / "rgb" / f"{frame.name}.png"))[:, :, ::-1]
        static_d = (
            cv2.imread(str(root / "static" / "depth" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED)
            / 5000.0
        )
        # Without noise, colour and depth differ from the background exactly on the mask.
        differs = np.any(frame.color_rgb != static_rgb, axis=-1)
        assert not differs[~mask].any()
        # The sensor's frames stop at its range (0.4-5 m); the background is unclipped.
        # (Margins of 1 mm: the PNGs round to 0.2 mm.)
        bg = ~mask & (static_d > 0.401) & (static_d < 4.999)
        np.testing.assert_allclose(frame.depth_m[bg], static_d[bg], atol=1e-6)
        assert (frame.depth_m[~mask & ((static_d < 0.399) | (static_d > 5.001))] == 0).all()
        assert (frame.depth_m[mask] < static_d[mask] + 1e-4).all()  # actors are in front
        n_dyn += int(mask.any())
    assert n_dyn >= 3


def test_depth_back_projects_onto_the_mesh(clean_seq):
    root, _ = clean_seq
    mesh = trimesh.load(root / "mesh.ply", process=False)
    seen = trimesh.load(root / "mesh_seen.ply", process=False)
    assert 0 < len(seen.faces) < len(mesh.faces)
    seq = open_sequence(root, DatasetConfig(layout="tum", depth_scale=5000.0))
    frame = seq[2]
    static_d = (
        cv2.imread(str(root / "static" / "depth" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED)
        / 5000.0
    )
    v, u = np.nonzero((static_d >= 0.4) & (static_d <= 5.0))  # mesh_seen: within range
    pick = np.random.default_rng(0).choice(len(v), 1500, replace=False)
    v, u = v[pick], u[pick]
    cam = seq.camera
    z = static_d[v, u]
    p_cam = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], 1)
    p_world = transform_points(frame.T_world_cam, p_cam)
    # Exact point-to-triangle distance against the nearest candidate triangles.
    for m in (mesh, seen):
        tri = m.triangles
        _, cand = cKDTree(tri.mean(axis=1)).query(p_world, k=16)
        closest = trimesh.triangles.closest_point(tri[cand.ravel()], np.repeat(p_world, 16, axis=0))
        dist = (
            np.linalg.norm(closest - np.repeat(p_world, 16, axis=0), axis=1).reshape(-1, 16).min(1)
        )
        # Depth PNGs quantise to 0.2 mm (units of 1/5000 m).
        assert np.percentile(dist, 99) < 5e-4 and dist.max() < 2e-3


def test_deterministic_for_a_seed(tmp_path):
    a, _ = _synth(tmp_path, "a", seed=5)
    b, _ = _synth(tmp_path, "b", seed=5)
    c, _ = _synth(tmp_path, "c", seed=6)
    name = sorted((a / "rgb").iterdir())[3].name
    assert (a / "rgb" / name).read_bytes() == (b / "rgb" / name).read_bytes()
    assert (a / "depth" / name).read_bytes() == (b / "depth" / name).read_bytes()
    assert (a / "rgb" / name).read_bytes() != (c / "rgb" / name).read_bytes()


def test_noise_model_is_kinect_like(tmp_path):
    root, _ = _synth(tmp_path, "noisy", actors=0, frames=2, width=160, height=120)
    seq = open_sequence(root, DatasetConfig(layout="tum", depth_scale=5000.0))
    frame = seq[1]
    exact = (
        cv2.imread(str(root / "static" / "depth" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED)
        / 5000.0
    )
    both = (frame.depth_m > 0) & (exact > 0)
    err = frame.depth_m[both] - exact[both]
    z = exact[both]
    near, far = z < np.percentile(z, 30), z > np.percentile(z, 70)
    assert np.std(err[far]) > 2 * np.std(err[near])  # grows with distance
    assert abs(np.mean(err)) < 0.005  # unbiased
    missing = (frame.depth_m == 0) & (exact > 0)
    assert 0.002 < missing.mean() < 0.3  # some holes, not many
    assert (frame.depth_m[exact > 5.0] == 0).all()  # past the range
    assert (exact > 5.0).any()


def test_pushed_objects_are_movers_that_only_the_all_movers_mask_has(tmp_path):
    root, _ = _synth(tmp_path, frames=8, width=160, height=120, noise="false", actors=0, objects=1)
    seq = open_sequence(root, DatasetConfig(layout="tum", depth_scale=5000.0))
    centroids = []
    for frame in seq:
        mask = cv2.imread(str(root / "masks" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED) > 0
        people = cv2.imread(str(root / "masks_people" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED)
        assert not people.any()  # no people in this scene: a person segmenter finds nothing
        static_d = (
            cv2.imread(str(root / "static" / "depth" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED)
            / 5000.0
        )
        assert mask.any() and (frame.depth_m[mask] < static_d[mask] + 1e-4).all()  # in front
        centroids.append(np.argwhere(mask).mean(axis=0))
    # It moves across the view (the camera sways much less than that).
    assert np.abs(np.diff(np.array(centroids)[:, 1])).sum() > 3
    kinds = {line.split()[-1] for line in (root / "actors.txt").read_text().splitlines()[1:]}
    assert kinds == {"object"}


def test_the_objects_preset_has_a_person_and_an_object(tmp_path):
    cfg = resolve_config(["synth-objects"], overrides=["synth.frames=4", "synth.width=96",
                                                       "synth.height=72"])  # fmt: skip
    run_synth(tmp_path / "s", cfg, progress=False)
    kinds = [line.split()[-1] for line in (tmp_path / "s" / "actors.txt").read_text().splitlines()]
    assert kinds[1:3] == ["person", "object"]
    assert len(list((tmp_path / "s" / "masks_people").glob("*.png"))) == 4
