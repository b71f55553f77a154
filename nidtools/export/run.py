"""``nid export RUN_DIR -o OUT``: the training set, written into a fresh folder that
replaces ``OUT`` only once it is complete."""

from __future__ import annotations

import os
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from nidtools import __version__
from nidtools.artifacts.frames import FramesReader
from nidtools.config import Config, config_to_yaml
from nidtools.errors import ArtifactError
from nidtools.export.formats import (
    DEPTH_PNG_SCALE,
    nerfstudio_transforms,
    write_colmap,
    write_nerfstudio,
    write_ply,
)
from nidtools.export.frames import (
    ExportFrame,
    FrameSource,
    frame_points,
    lost_frames,
    one_per_voxel,
    select,
)
from nidtools.progress import Progress
from nidtools.slam.run.checkpoint import SlamCheckpoint
from nidtools.threads import resolve_threads

PLY_NAME = "points3D.ply"
TRAINERS = {
    "nerfstudio": "ns-train splatfacto --data {out}   (or depth-nerfacto, to use depth/)",
    "colmap": "python simple_trainer.py default --data_dir {out} --data_factor 1   "
    "(gsplat's examples/; 3DGS: python train.py -s {out})",
}


@dataclass
class ExportSummary:
    out_dir: Path
    format: str
    exported: int
    tracked: int
    lost: int
    which: str
    images: str
    mask_source: str
    ignored_share: tuple[float, float, float]
    """Share of each image the trainer is told to ignore: mean, min, max."""
    points: int
    seconds: float
    written: list[Path] = field(default_factory=list)

    def lines(self) -> list[str]:
        mean, lo, hi = self.ignored_share
        return [
            f"exported {self.exported} frames ({self.which}, {self.images} images) of "
            f"{self.tracked} tracked; {self.lost} lost frames left out",
            f"the trainer ignores {100 * mean:.1f}% of an image on average "
            f"({100 * lo:.1f}-{100 * hi:.1f}%): the dynamic masks of {self.mask_source}",
            f"{self.points} points for initialisation; {self.seconds:.1f} s",
            "wrote " + ", ".join(str(p) for p in self.written),
            "next: " + TRAINERS[self.format].format(out=self.out_dir),
        ]


def _write_images(folder: Path, f: ExportFrame) -> None:
    """The frame's colour, mask (255 keep, 0 ignore) and depth (uint16 mm) PNGs."""
    bgr = np.ascontiguousarray(f.color_rgb[..., ::-1])
    depth_mm = np.clip(np.round(f.depth_m * DEPTH_PNG_SCALE), 0, 65535).astype(np.uint16)
    keep = np.where(f.ignore, 0, 255).astype(np.uint8)
    for sub, image in (("images", bgr), ("masks", keep), ("depth", depth_mm)):
        path = folder / sub / f"{f.name}.png"
        if not cv2.imwrite(str(path), image):
            raise ArtifactError(f"cannot write {path}")


def _replace_folder(tmp: Path, out: Path, overwrite: bool) -> None:
    """Put the finished folder ``tmp`` at ``out`` (an earlier export moved aside first)."""
    old = None
    if out.exists():
        if not overwrite:
            raise ArtifactError(f"{out} exists: pass --overwrite to replace it, or another -o")
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def export_run(
    run_dir: Path,
    out_dir: Path,
    config: Config,
    frames_path: Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> ExportSummary:
    """Export a slam run as ``config.export`` says (see :mod:`nidtools.export`).

    Raises:
        ArtifactError: no run there, its frames file missing or of another sequence,
            ``--images inpainted`` without ``inpainted.h5``, an existing ``out_dir``
            without ``overwrite``, or an output that cannot be written.
    """
    t0 = time.perf_counter()
    cfg = config.export
    run_dir, out = Path(run_dir), Path(out_dir)
    if not (run_dir / "ckpt.pt").is_file():
        raise ArtifactError(f"{run_dir} holds no ckpt.pt: give a run folder of nid slam")
    if out.exists() and not overwrite:
        raise ArtifactError(f"{out} exists: pass --overwrite to replace it, or another -o")
    ckpt = SlamCheckpoint(run_dir / "ckpt.pt")
    frames_path = frames_path or ckpt.frames_path()
    if frames_path is None:
        raise ArtifactError(
            f"the frames file of {run_dir / 'ckpt.pt'} ({ckpt.stored_frames_path}) is not "
            "there: give it with --frames-file"
        )
    lost = lost_frames(run_dir)
    with FramesReader(frames_path) as reader:
        ckpt.check_frames(reader)
        source = FrameSource(run_dir, ckpt, reader, cfg)
        try:
            chosen = select(source.poses, source.keyframe_frames, lost, cfg)
            if not chosen:
                raise ArtifactError(f"{run_dir} has no tracked frame to export")
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
            shutil.rmtree(tmp, ignore_errors=True)
            for sub in ("images", "masks", "depth"):
                (tmp / sub).mkdir(parents=True)
            try:
                ignored, n_points, written = _write(tmp, source, chosen, reader, config, progress)
                _replace_folder(tmp, out, overwrite)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        finally:
            source.close()
    return ExportSummary(
        out, cfg.format, len(chosen), len(source.poses), len(lost), cfg.frames, cfg.images,
        source.mask_source(chosen), ignored, n_points, time.perf_counter() - t0,
        [out / name for name in written],
    )  # fmt: skip


def _write(
    tmp: Path,
    source: FrameSource,
    chosen: list[int],
    reader: FramesReader,
    config: Config,
    progress: bool,
) -> tuple[tuple[float, float, float], int, list[str]]:
    """Every file of the export into ``tmp``; returns the share of each image ignored
    (mean, min, max), the number of points, and what was written (relative to ``tmp``)."""
    cfg = config.export
    camera = reader.camera
    pts: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    shares: list[float] = []
    workers = max(resolve_threads(cfg.threads), 1)
    with (
        ThreadPoolExecutor(workers) as pool,
        Progress(len(chosen), "export", "frame", enabled=progress) as bar,
    ):
        pending = []
        for f in source.frames(chosen):
            shares.append(float(f.ignore.mean()))
            pending.append(pool.submit(_write_images, tmp, f))
            if cfg.points:
                p, c = frame_points(f, camera, cfg.point_stride)
                pts.append(p)
                cols.append(c)
            bar.update()
        for job in pending:
            job.result()
    poses = [(f"frame_{i:05d}", source.pose(i)) for i in chosen]
    points, colors = np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
    if pts:
        points, colors = one_per_voxel(np.concatenate(pts), np.concatenate(cols), cfg.point_voxel_m)
    written = ["images", "masks", "depth"]
    if cfg.format == "nerfstudio":
        if cfg.points:
            write_ply(tmp / PLY_NAME, points, colors)
            written.append(PLY_NAME)
        transforms = nerfstudio_transforms(camera, poses, PLY_NAME if cfg.points else None)
        write_nerfstudio(tmp / "transforms.json", transforms)
        written.insert(0, "transforms.json")
    else:
        write_colmap(tmp / "sparse" / "0", camera, poses, points, colors)
        written.insert(0, "sparse/0")
    provenance = {
        "format": "nidtools.export",
        "format_version": 1,
        "nidtools_version": __version__,
        "frames": [int(i) for i in chosen],
        "config": yaml.safe_load(config_to_yaml(config))["export"],
    }
    (tmp / "export.yaml").write_text(yaml.safe_dump(provenance, sort_keys=False))
    ignored = (float(np.mean(shares)), float(np.min(shares)), float(np.max(shares)))
    return ignored, len(points), written
