"""``nid export``: each format read back by a reader of its own (pycolmap for COLMAP; for
nerfstudio, its ``nerfstudio-data`` parser's reading of ``transforms.json``, restated
below from its source), poses to 1e-5 and intrinsics exact on a synthetic run."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy import ndimage

from nidtools.artifacts.frames import FramesReader
from nidtools.config import resolve_config
from nidtools.errors import ArtifactError
from nidtools.export import export_run
from nidtools.export.frames import whole_repairs
from nidtools.slam import run_slam
from nidtools.slam.run.checkpoint import SlamCheckpoint
from nidtools.trajectory import read_tum_trajectory
from tests.helpers.cli import assert_one_line_error, run_nid
from tests.helpers.slam_frames import FAST, make_frames

pycolmap = pytest.importorskip("pycolmap", reason="pip install -e '.[test]' (pycolmap)")


@pytest.fixture(scope="module")
def crowd_run(tmp_path_factory):
    """A slam run over 10 synthetic frames with two people walking through."""
    root = tmp_path_factory.mktemp("export")
    frames = make_frames(root, frames=10, actors=2)
    cfg = resolve_config(
        overrides=[*FAST, "slam.keyframes.strategy=every", "slam.keyframes.every_n=3"]
    )
    run_slam(frames, root / "run", cfg, progress=False, save_masks=True, save_inpainted=True)
    return root / "run", frames


def _export(run, out, *overrides):
    cfg = resolve_config(overrides=list(overrides))
    return export_run(run, out, cfg, progress=False)


def _truth(run):
    """Frame index -> T_out_cam (the run's poses in traj.txt's frame) and the camera."""
    ckpt = SlamCheckpoint(run / "ckpt.pt")
    poses = {i: ckpt.T_out_world @ T for i, T in ckpt.poses().items()}
    with FramesReader(ckpt.frames_path()) as reader:
        return poses, reader.camera, [k for k in sorted(ckpt.keyframe_masks())]


def test_colmap_model_is_read_back_by_pycolmap(crowd_run, tmp_path):
    run, _ = crowd_run
    summary = _export(run, tmp_path / "cm", "export.format=colmap", "export.frames=all")
    poses, camera, _ = _truth(run)
    rec = pycolmap.Reconstruction(str(tmp_path / "cm" / "sparse" / "0"))
    cam = rec.cameras[1]
    assert cam.model.name == "PINHOLE" and (cam.width, cam.height) == (camera.width, camera.height)
    assert cam.params.tolist() == [camera.fx, camera.fy, camera.cx, camera.cy]  # exact
    assert len(rec.images) == summary.exported == len(poses)
    for image in rec.images.values():
        index = int(image.name.removeprefix("frame_").removesuffix(".png"))
        T_cam_world = np.eye(4)
        T_cam_world[:3] = image.cam_from_world().matrix()
        np.testing.assert_allclose(np.linalg.inv(T_cam_world), poses[index], atol=1e-5)
        assert (tmp_path / "cm" / "images" / image.name).is_file()
    assert len(rec.points3D) == summary.points > 100


def test_nerfstudio_transforms_read_as_its_parser_reads_them(crowd_run, tmp_path):
    """As nerfstudio's parser: shared fl_x/fl_y/cx/cy/w/h, transform_matrix in OpenGL
    axes, a mask's nonzero pixels kept, depth PNGs times depth_unit_scale_factor 1e-3."""
    run, _ = crowd_run
    out = tmp_path / "ns"
    summary = _export(run, out)
    poses, camera, keyframes = _truth(run)
    meta = json.loads((out / "transforms.json").read_text())
    assert [meta[k] for k in ("fl_x", "fl_y", "cx", "cy", "w", "h")] == [
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        camera.width,
        camera.height,
    ]
    assert meta["camera_model"] == "OPENCV" and meta["k1"] == meta["p2"] == 0.0
    assert (out / meta["ply_file_path"]).is_file()
    exported = []
    ckpt = SlamCheckpoint(run / "ckpt.pt")
    masks = ckpt.keyframe_masks()
    with FramesReader(ckpt.frames_path()) as reader:
        for frame in meta["frames"]:
            index = int(frame["file_path"].split("_")[-1].removesuffix(".png"))
            exported.append(index)
            T_cv = np.array(frame["transform_matrix"]) @ np.diag([1.0, -1.0, -1.0, 1.0])
            np.testing.assert_allclose(T_cv, poses[index], atol=1e-5)
            keep = cv2.imread(str(out / frame["mask_path"]), cv2.IMREAD_UNCHANGED)
            assert keep.ndim == 2  # one channel, as the parser requires
            ignore = masks[index] if masks[index] is not None else np.zeros(keep.shape, bool)
            np.testing.assert_array_equal(keep.astype(bool), ~ignore)
            depth = cv2.imread(str(out / frame["depth_file_path"]), cv2.IMREAD_UNCHANGED) * 1e-3
            want = np.where(ignore, 0, reader[index].depth_m)
            assert np.abs(depth - want).max() <= 0.0005 + 1e-9
            assert not depth[ignore].any()  # no depth where the trainer is told to ignore
    assert exported == keyframes and summary.exported == len(keyframes)
    assert 0 < summary.ignored_share[0] < 0.5  # people in view, the masks say so


def test_inpainted_images_show_only_people_removed_whole(crowd_run, tmp_path):
    # A dynamic region is shown repaired when inpainting filled it whole (at least
    # min_filled_share of it), else exported as it was and ignored whole; recomputed
    # here with scipy's labelling, not the export's.
    run, _ = crowd_run
    out = tmp_path / "inp"
    share = 0.9
    summary = _export(
        run, out, "export.images=inpainted", "export.frames=all",
        f"export.min_filled_share={share}",
    )  # fmt: skip
    original = _export(run, tmp_path / "orig", "export.frames=all")
    shown_any = rejected_any = False
    with FramesReader(run / "inpainted.h5") as repaired:
        at = {round(float(t), 6): k for k, t in enumerate(repaired.timestamps_s)}
        with FramesReader(SlamCheckpoint(run / "ckpt.pt").frames_path()) as reader:
            for index in range(len(reader)):
                rep = repaired[at[round(reader.timestamps_s[index], 6)]]
                labels, n = ndimage.label(rep.mask_raw, structure=np.ones((3, 3)))
                whole = np.zeros(n + 1, bool)
                for r in range(1, n + 1):
                    region = labels == r
                    whole[r] = (region & ~rep.mask).sum() >= share * region.sum()
                shown = whole[labels] & ~rep.mask  # rep.mask: what inpainting could not fill
                shown_any |= bool(whole[1:].any())
                rejected_any |= bool((~whole[1:]).any())
                name = f"frame_{index:05d}.png"
                rgb = cv2.imread(str(out / "images" / name))[..., ::-1]
                want = np.where(shown[..., None], rep.color_rgb, reader[index].color_rgb)
                np.testing.assert_array_equal(rgb, want)
                keep = cv2.imread(str(out / "masks" / name), cv2.IMREAD_UNCHANGED) > 0
                np.testing.assert_array_equal(keep, ~(rep.mask_raw & ~shown))
    assert shown_any and rejected_any  # both kinds of region were there to check
    assert summary.ignored_share[0] < original.ignored_share[0]  # inpainting removed some


def test_whole_repairs_keeps_a_region_filled_whole_and_drops_a_half_filled_one():
    dynamic = np.zeros((20, 30), bool)
    dynamic[2:8, 2:8] = True  # 36 pixels, 1 left unfilled: 97% filled
    dynamic[10:18, 15:25] = True  # 80 pixels, half unfilled
    unfilled = np.zeros_like(dynamic)
    unfilled[2, 2] = True
    unfilled[10:14, 15:25] = True
    kept = whole_repairs(dynamic, unfilled, 0.95)
    want = np.zeros_like(dynamic)
    want[2:8, 2:8] = True
    want[2, 2] = False
    np.testing.assert_array_equal(kept, want)
    assert not whole_repairs(dynamic, unfilled, 0.99).any()  # 35/36 < 0.99
    assert whole_repairs(dynamic, unfilled, 0.5)[14:18, 15:25].all()


def test_lost_frames_are_never_exported(crowd_run, tmp_path):
    run, _ = crowd_run
    copy = tmp_path / "run"
    copy.mkdir()
    for f in run.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    log = copy / "log.jsonl"
    records = [json.loads(line) for line in log.read_text().splitlines()]
    for r in records:
        if r.get("frame") in (4, 5):
            r["lost"] = "test"
        if r.get("frame") == 5:
            r["recovered"] = "keyframe 0 from features"
    log.write_text("".join(json.dumps(r) + "\n" for r in records))
    summary = _export(copy, tmp_path / "cm", "export.format=colmap", "export.frames=all")
    names = {
        im.name for im in pycolmap.Reconstruction(str(tmp_path / "cm/sparse/0")).images.values()
    }
    assert "frame_00004.png" not in names and "frame_00005.png" in names
    assert summary.lost == 1 and summary.exported == len(names)


def test_every_nth_frame_and_refusals(crowd_run, tmp_path, capsys):
    run, _ = crowd_run
    summary = _export(run, tmp_path / "e", "export.frames=every", "export.every_n=4")
    meta = json.loads((tmp_path / "e" / "transforms.json").read_text())
    assert [f["file_path"] for f in meta["frames"]] == [
        f"images/frame_{i:05d}.png" for i in (0, 4, 8)
    ]
    assert summary.exported == 3
    with pytest.raises(ArtifactError, match="--overwrite"):
        _export(run, tmp_path / "e")
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("ckpt.pt", "log.jsonl"):
        (bare / name).write_bytes((run / name).read_bytes())
    with pytest.raises(ArtifactError, match="--save-inpainted"):
        _export(bare, tmp_path / "f", "export.images=inpainted")
    assert not (tmp_path / "f").exists()  # nothing half-written
    code, _, err = run_nid(capsys, "export", tmp_path, "-o", tmp_path / "g")
    assert_one_line_error(code, err, "holds no ckpt.pt")


def test_the_command_says_what_to_run_next(crowd_run, tmp_path, capsys):
    run, _ = crowd_run
    code, out, err = run_nid(capsys, "export", run, "--format", "colmap", "-o", tmp_path / "c")
    assert code == 0, err
    assert "ignores" in out and "simple_trainer.py" in out
    assert read_tum_trajectory(run / "traj.txt").timestamps_s.size >= 10
