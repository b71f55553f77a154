"""The map seam, proven by a kind the library does not know: ``sdf_voxels.py`` (a dense
SDF voxel grid with its own config, compositing and losses, registered from its own
module) goes through ``run_slam``, its mapping process, checkpoints, ``--resume`` and
``extract_mesh`` exactly as the grids do."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

import nidtools
from nidtools.config import resolve_config
from nidtools.evaluate import evaluate_reconstruction, evaluate_trajectory
from nidtools.mesh import extract_mesh
from nidtools.slam import run_slam
from nidtools.slam.run.checkpoint import load_checkpoint
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.slam_frames import FAST
from tests.slam.mapping.sdf_voxels import KIND

pytestmark = pytest.mark.slow

SETS = [
    *FAST,
    f"slam.map.kind={KIND}",
    "slam.map.truncation_m=0.1",  # one of the kind's own keys
    "slam.mapping.lr_grid=0.05",
    "slam.threads=2",  # the kind crosses into the mapping process too
]


def _seq(frames_path: Path) -> Path:
    return frames_path.parent.parent / "seq"


def test_no_module_of_the_library_knows_the_second_kind():
    package = Path(nidtools.__file__).parent
    assert not [p for p in package.rglob("*.py") if KIND in p.read_text()]


def test_a_second_map_kind_tracks_maps_checkpoints_resumes_and_meshes(synth_frames, tmp_path):
    cfg = resolve_config(overrides=SETS)
    a, b = tmp_path / "a", tmp_path / "b"
    summary = run_slam(synth_frames, a, cfg, progress=False)
    assert summary.tracked == 16 and summary.mapping_peak_rss_mb > 0  # mapped beside tracking
    # Tracking does not read the map: the same accuracy as with the grids (0.31 cm).
    gt = read_tum_trajectory(_seq(synth_frames) / "groundtruth.txt")
    est = read_tum_trajectory(a / "traj.txt")
    assert evaluate_trajectory(est, gt, cfg.evaluate).ate_trans_m.rmse < 0.005
    # The checkpoint stores the kind's resolved section and the kind's own map.
    payload = load_checkpoint(a / "ckpt.pt")
    stored = yaml.safe_load(payload["config_yaml"])["slam"]["map"]
    assert stored["kind"] == KIND and stored["truncation_m"] == 0.1
    assert stored["voxel_m"] == 0.05 and stored["sharpness_m"] == 0.01  # its defaults
    assert set(payload["state"]["map"]) == {"grid.table"}

    # Stopped at frame 8 and resumed: the run never interrupted, bit for bit.
    run_slam(synth_frames, b, cfg, progress=False, end=8)
    run_slam(synth_frames, b, cfg, progress=False, resume=b / "ckpt.pt")
    assert (a / "traj.txt").read_text() == (b / "traj.txt").read_text()
    maps = [load_checkpoint(d / "ckpt.pt")["state"]["map"]["grid.table"] for d in (a, b)]
    assert torch.equal(*maps)

    # The map learnt distances: free space stays near +1 truncation, the surface crosses 0.
    table = maps[0][:, 0]
    assert float(table.min()) < -0.2 and float(table.max()) > 0.9
    mesh = extract_mesh(a / "ckpt.pt", a / "mesh.ply", cfg.mesh)
    assert mesh.faces > 1000
    rec = evaluate_reconstruction(
        a / "mesh.ply", _seq(synth_frames) / "mesh_seen.ply", cfg.evaluate
    )
    # Measured: accuracy 3.5 cm, completion 9.2 cm, 55% within 5 cm (the grids on the
    # same run: 3.6 cm, 5.4 cm, 71%): a real surface of the room, from another map.
    assert rec.accuracy_cm < 4.5 and rec.completion_cm < 12 and rec.completion_ratio_pct > 45
