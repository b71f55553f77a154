"""Dynamic scenes: masking keeps tracking and the map clean; inpainting repairs the frames.

Small sequences (160x120, 24 frames) so that the suite stays fast; the full-size
figures of the issue's bars come from bench/bench_dynamic.py.
"""

import json

import pytest
import trimesh

from nidtools.artifacts import FramesReader
from nidtools.config import resolve_config
from nidtools.evaluate import evaluate_trajectory
from nidtools.evaluate.dynamic import actor_vertex_share, inpainting_metrics
from nidtools.mesh import extract_mesh
from nidtools.slam import run_slam
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.slam_frames import FAST, make_frames

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("dynamic")
    walking = make_frames(root / "walking", actors=2, frames=24)
    static = make_frames(root / "static", actors=0, frames=24)
    out = {}
    for name, frames, extra in (
        ("static", static, []),
        ("masked", walking, []),
        ("unmasked", walking, ["slam.use_masks=false"]),
    ):
        cfg = resolve_config(overrides=[*FAST, "slam.mapping.iters=5", "mesh.voxel_m=0.04", *extra])
        run_slam(frames, root / name, cfg, progress=False, save_inpainted=(name == "masked"))
        extract_mesh(root / name / "ckpt.pt", root / name / "mesh.ply", cfg.mesh)
        out[name] = root / name
    out["seq"] = root / "walking" / "seq"
    return out


def _ate(run, seq):
    est = read_tum_trajectory(run / "traj.txt")
    gt = read_tum_trajectory(seq / "groundtruth.txt")
    return evaluate_trajectory(est, gt, resolve_config().evaluate).ate_trans_m.rmse


def test_masking_keeps_tracking_as_good_as_in_the_static_scene(runs):
    static = _ate(runs["static"], runs["seq"])  # same camera path, no actors
    masked = _ate(runs["masked"], runs["seq"])
    unmasked = _ate(runs["unmasked"], runs["seq"])
    assert masked < 0.02
    # With the defaults (segmenter masks and motion masks). Seeds 0-2, static 0.40 cm:
    # masked 0.80 / 0.67 / 0.86 cm (0.72 / 0.62 / 1.16 without motion masks): 24 frames at
    # 160x120 vary by that much from any change of the mask.
    assert masked < 1.5 * static + 0.005
    assert unmasked > 3 * masked  # the people drag the unmasked tracker along


def _actor_vertex_share(mesh_path, seq):
    return actor_vertex_share(trimesh.load(mesh_path, process=False).vertices, seq / "actors.txt")


def test_the_mesh_holds_no_actor(runs):
    masked = _actor_vertex_share(runs["masked"] / "mesh.ply", runs["seq"])
    unmasked = _actor_vertex_share(runs["unmasked"] / "mesh.ply", runs["seq"])
    assert masked < 0.002
    assert unmasked > 5 * max(masked, 1e-4)  # the check does see actors when they are there


def test_inpainting_against_the_actor_free_ground_truth(runs):
    with FramesReader(runs["masked"] / "inpainted.h5") as r:
        assert r.attrs["content"] == "inpainted"
    m = inpainting_metrics(runs["masked"] / "inpainted.h5", runs["seq"])
    # Measured at this size: 50% filled, 2.1 cm median depth error, 23 dB.
    assert m.frames >= 10
    assert m.filled_share > 0.3
    assert m.depth_median_error_cm < 3.0
    assert m.psnr_db > 20


def test_only_frames_that_feed_mapping_are_inpainted_unless_the_repair_is_saved(runs, tmp_path):
    """The repair feeds mapping alone: a frame that sends no round (here every other, as
    a realtime run's dropped rounds) is not inpainted, unless ``inpainted.h5`` asks."""
    frames = runs["seq"].parent / "pre" / "frames.h5"
    cfg = resolve_config(overrides=[*FAST, "slam.mapping.every=2"])

    def inpainted(name: str, save: bool) -> dict[int, bool]:
        run_slam(frames, tmp_path / name, cfg, progress=False, end=10, save_inpainted=save)
        records = [json.loads(line) for line in (tmp_path / name / "log.jsonl").open()]
        return {
            r["frame"]: r["inpaint_masked"] is not None
            for r in records
            if "frame" in r and r["frame"] > 0 and r["dynamic_share"] > 0
        }

    mapped_only = inpainted("mapped", save=False)
    assert len(mapped_only) >= 6
    assert mapped_only == {k: k % 2 == 0 for k in mapped_only}
    every = inpainted("saved", save=True)
    assert every.keys() == mapped_only.keys() and all(every.values())
