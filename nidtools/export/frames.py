"""The frames of an export, read from a run's artifacts: which are exported, their poses
in ``traj.txt``'s frame, their images, depth and the pixels a trainer must ignore."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from nidtools.artifacts.frames import FramesReader
from nidtools.artifacts.masks import MASKS_FILENAME, read_masks
from nidtools.artifacts.slam_log import LOG_FILENAME, frame_records, read_records
from nidtools.camera import PinholeCamera
from nidtools.config import ExportConfig
from nidtools.errors import ArtifactError
from nidtools.slam.alignment.frame_depth import static_depth
from nidtools.slam.graph.keyframes import backproject
from nidtools.slam.run.checkpoint import SlamCheckpoint

INPAINTED_FILENAME = "inpainted.h5"


@dataclass
class ExportFrame:
    """One exported image.

    Attributes:
        index: the frame's index in ``frames.h5``.
        name: file stem of its image, mask and depth (``frame_00012``).
        T_out_cam: (4, 4) float64 camera-to-world in ``traj.txt``'s frame, OpenCV axes.
        color_rgb: (H, W, 3) uint8, as stored or as inpainting repaired it.
        depth_m: (H, W) float32 metres, 0 where invalid or ignored.
        ignore: (H, W) bool, the pixels a trainer must not learn from.
    """

    index: int
    name: str
    T_out_cam: np.ndarray
    color_rgb: np.ndarray
    depth_m: np.ndarray
    ignore: np.ndarray


@dataclass
class Selection:
    """The frames an export takes, and why the others are left out."""

    frames: list[int]
    """Indices in ``frames.h5``, in order."""
    tracked: int
    lost: int
    """Tracked frames whose track was lost and not recovered (never exported)."""
    mask_source: str
    """Where the masks come from: ``masks.h5``, ``ckpt.pt`` or the segmenter's alone."""


def lost_frames(run_dir: Path) -> set[int]:
    """Frames ``log.jsonl`` marks lost and not recovered (their pose is the motion
    model's guess); ArtifactError without a readable log."""
    path = run_dir / LOG_FILENAME
    try:
        records = frame_records(read_records(path))
    except OSError as exc:
        raise ArtifactError(
            f"{path} cannot be read ({exc.strerror or exc}): without it the lost frames are unknown"
        ) from None
    return {int(r["frame"]) for r in records if r.get("lost") and not r.get("recovered")}


def select(
    poses: dict[int, np.ndarray], keyframes: list[int], lost: set[int], cfg: ExportConfig
) -> list[int]:
    """The frames ``cfg.frames`` names among the tracked ones (``poses``' keys), not lost,
    in order."""
    usable = sorted(i for i in poses if i not in lost)
    if cfg.frames == "all":
        return usable
    if cfg.frames == "every":
        return usable[:: cfg.every_n]
    kept = set(usable)
    return [i for i in sorted(keyframes) if i in kept]


class FrameSource:
    """Reads each exported frame from the artifacts: colour and depth from ``frames.h5``
    (or ``inpainted.h5``), the dynamic mask from ``masks.h5``, else the keyframe's in
    ``ckpt.pt``, else the segmenter's in ``frames.h5``."""

    def __init__(
        self, run_dir: Path, ckpt: SlamCheckpoint, reader: FramesReader, cfg: ExportConfig
    ):
        self.reader, self.cfg = reader, cfg
        self.poses = ckpt.poses()
        self.T_out_world = ckpt.T_out_world
        self.keyframe_masks = ckpt.keyframe_masks()
        self.keyframe_frames = sorted(self.keyframe_masks)
        self.shape = (reader.camera.height, reader.camera.width)
        self.masks: dict[int, np.ndarray] = {}
        if (run_dir / MASKS_FILENAME).is_file():
            frames, codes = read_masks(run_dir / MASKS_FILENAME)
            self.masks = {int(i): codes[k] for k, i in enumerate(frames)}
        self.inpainted: FramesReader | None = None
        self._inpainted_at: dict[float, int] = {}
        if cfg.images == "inpainted":
            path = run_dir / INPAINTED_FILENAME
            if not path.is_file():
                raise ArtifactError(
                    f"--images inpainted needs {path}: run slam with --save-inpainted, or "
                    "export the original images (the trainer then ignores every masked pixel)"
                )
            self.inpainted = FramesReader(path)
            stamps = self.inpainted.timestamps_s
            self._inpainted_at = {round(float(t), 6): k for k, t in enumerate(stamps)}

    def mask_source(self, frames: list[int]) -> str:
        if self.masks and all(i in self.masks for i in frames):
            return f"{MASKS_FILENAME} (segmenter and motion masks)"
        if all(i in self.keyframe_masks for i in frames):
            return "ckpt.pt's keyframes (segmenter and motion masks)"
        return "frames.h5's segmenter masks (run slam with --save-masks for its motion masks)"

    def dynamic(self, index: int, segmenter: np.ndarray | None) -> np.ndarray:
        """(H, W) bool: the frame's dynamic mask as slam used it, where it is known."""
        if index in self.masks:
            return self.masks[index] > 0
        if index in self.keyframe_masks:
            kf = self.keyframe_masks[index]
            return np.zeros(self.shape, bool) if kf is None else kf
        return np.zeros(self.shape, bool) if segmenter is None else segmenter

    def frame(self, index: int) -> ExportFrame:
        f = self.reader.read(index, raw=False)
        dynamic = self.dynamic(index, f.mask)
        color, depth, ignore = f.color_rgb, f.depth_m, dynamic
        if self.inpainted is not None:
            k = self._inpainted_at.get(round(f.timestamp_s, 6))
            if k is None:
                raise ArtifactError(f"{self.inpainted.path} has no repair of frame {index}")
            rep = self.inpainted.read(k, raw=False)  # rep.mask: what it could not fill
            dynamic = self.inpainted.read_field("mask_raw", k).astype(bool)
            kept = whole_repairs(dynamic, rep.mask, self.cfg.min_filled_share)
            if kept.any():
                color[kept] = rep.color_rgb[kept]  # f's own arrays, read for this call
                depth[kept] = rep.depth_m[kept]
            ignore = dynamic & ~kept
        depth = static_depth(depth, ignore)
        return ExportFrame(index, f"frame_{index:05d}", self.pose(index), color, depth, ignore)

    def pose(self, index: int) -> np.ndarray:
        """(4, 4) ``T_out_cam`` of a tracked frame, in ``traj.txt``'s frame."""
        return self.T_out_world @ self.poses[index]

    def frames(self, indices: list[int]) -> Iterator[ExportFrame]:
        for i in indices:
            yield self.frame(i)

    def close(self) -> None:
        if self.inpainted is not None:
            self.inpainted.close()


def whole_repairs(dynamic: np.ndarray, unfilled: np.ndarray, min_filled_share: float) -> np.ndarray:
    """(H, W) bool: the repaired pixels an export shows, those of the dynamic regions
    (8-connected parts of ``dynamic``, (H, W) bool) that inpainting filled at least
    ``min_filled_share`` of (``unfilled`` (H, W) bool: the pixels it could not).

    A region filled only in part is left as it was: its remnant (a person's legs)
    makes the segmenter, and a trainer, see a person in the filled part too.
    """
    if not dynamic.any():
        return np.zeros_like(dynamic)
    n, cv_labels, stats, _ = cv2.connectedComponentsWithStats(
        dynamic.view(np.uint8), connectivity=8
    )
    labels = np.asarray(cv_labels, dtype=np.int32)
    area = np.asarray(stats)[:, cv2.CC_STAT_AREA]
    missing = np.bincount(labels[unfilled & dynamic], minlength=n)
    whole = area - missing >= min_filled_share * area
    whole[0] = False  # the static background
    if not whole.any():
        return np.zeros_like(dynamic)
    return whole[labels] & ~unfilled


def frame_points(
    f: ExportFrame, camera: PinholeCamera, stride: int
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float64 points in ``traj.txt``'s frame and (N, 3) uint8 colours of every
    ``stride``-th pixel of a frame's valid, not ignored depth."""
    colors = f.color_rgb[::stride, ::stride][f.depth_m[::stride, ::stride] > 0]
    return backproject(f.depth_m, camera, f.T_out_cam, stride), colors


def one_per_voxel(
    points: np.ndarray, colors: np.ndarray, voxel_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The first point (in order) of each ``voxel_m`` voxel, and its colour."""
    if len(points) == 0:
        return points.reshape(0, 3), colors.reshape(0, 3)
    cells = np.floor(points / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    # One int64 key per voxel: numpy's unique on rows sorts a void view, 10x slower.
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, first = np.unique(keys, return_index=True)  # first occurrences (a stable sort)
    first.sort()
    return points[first], colors[first]
