"""Frames and the lazy sequence that every dataset reader returns."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nidtools.camera import PinholeCamera, Undistorter
from nidtools.config import DatasetConfig
from nidtools.errors import DatasetError
from nidtools.imageio import read_color, read_depth
from nidtools.trajectory import Trajectory, read_trajectory

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameRecord:
    """Where one frame's files are, before anything is read.

    ``T_world_cam`` is the (4, 4) float64 ground-truth camera-to-world pose, or None.
    """

    timestamp_s: float
    color_path: Path
    depth_path: Path
    T_world_cam: np.ndarray | None
    name: str


@dataclass(frozen=True)
class RGBDFrame:
    """One RGB-D frame.

    Attributes:
        index: position in the selected sequence (after start/end/stride).
        timestamp_s: seconds (Replica: the frame number).
        name: colour file stem, the key for external per-frame files.
        color_rgb: (H, W, 3) uint8 RGB.
        depth_m: (H, W) float32 metres along the optical axis, 0 = invalid.
        T_world_cam: (4, 4) float64 ground-truth camera-to-world pose, or None.
    """

    index: int
    timestamp_s: float
    name: str
    color_rgb: np.ndarray
    depth_m: np.ndarray
    T_world_cam: np.ndarray | None


class RGBDSequence:
    """A lazily read RGB-D sequence: files are opened only when a frame is asked for.

    Attributes:
        root: the dataset folder.
        layout: ``tum``, ``replica`` or ``folder``.
        camera: intrinsics of the frames this sequence yields (undistorted when
            ``undistort`` is on and the raw camera has distortion).
        raw_camera: the calibration of the files on disk.
        depth_scale: PNG units per metre.
        skipped_no_depth: colour frames dropped for lack of a depth frame.
        gt_range_s: (first, last) timestamp of the ground truth, or None without one.
        gt_max_span_s: the interpolation's largest span between two ground-truth samples.
        gt_path: the ground-truth trajectory file (TUM format) the poses were
            interpolated from, or None (none, or one pose per frame as in Replica).
        camera_source: where the calibration came from, in words (``preset freiburg1:
            rgb.txt names rgbd_dataset_freiburg1_xyz.bag``), for ``nid preprocess``'s
            report and the artifact.
    """

    def __init__(
        self,
        root: Path,
        layout: str,
        records: list[FrameRecord],
        camera: PinholeCamera,
        depth_scale: float,
        undistort: bool = True,
        skipped_no_depth: int = 0,
        gt_range_s: tuple[float, float] | None = None,
        gt_max_span_s: float | None = None,
        gt_path: Path | None = None,
        camera_source: str = "",
    ):
        self.root = Path(root)
        self.camera_source = camera_source
        self.gt_path = gt_path
        self.layout = layout
        self._records = records
        self.raw_camera = camera
        self.depth_scale = float(depth_scale)
        self._undistorter = Undistorter(camera) if undistort and camera.is_distorted else None
        self.camera = camera.undistorted() if self._undistorter else camera
        self.skipped_no_depth = skipped_no_depth
        self.gt_range_s = gt_range_s
        self.gt_max_span_s = gt_max_span_s

    def ground_truth_gaps(self) -> tuple[int, int]:
        """Frames without a ground-truth pose: (outside the ground truth's time range, in
        a gap of it longer than :attr:`gt_max_span_s`); (0, 0) without ground truth."""
        if self.gt_range_s is None:
            return 0, 0
        lo, hi = self.gt_range_s
        missing = np.array([r.timestamp_s for r in self._records if r.T_world_cam is None])
        outside = int(np.count_nonzero((missing < lo) | (missing > hi)))
        return outside, len(missing) - outside

    @property
    def undistorter(self) -> Undistorter | None:
        """What turns raw images into this sequence's frames, or None if they are used as is."""
        return self._undistorter

    def __len__(self) -> int:
        return len(self._records)

    @property
    def timestamps_s(self) -> np.ndarray:
        """(N,) float64 seconds."""
        return np.array([r.timestamp_s for r in self._records], dtype=np.float64)

    @property
    def records(self) -> list[FrameRecord]:
        return list(self._records)

    def __getitem__(self, index: int) -> RGBDFrame:
        rec = self._records[index]
        color = read_color(rec.color_path)
        depth = read_depth(rec.depth_path, self.depth_scale)
        H, W = self.raw_camera.height, self.raw_camera.width
        if color.shape[:2] != (H, W):
            raise DatasetError(
                f"colour image {rec.color_path} is {color.shape[1]}x{color.shape[0]} but the "
                f"camera is {W}x{H} ({self.camera_source or 'as configured'}): give this "
                "camera's calibration (dataset.intrinsics, or an intrinsics.yaml beside the data)"
            )
        if depth.shape != (H, W):
            raise DatasetError(
                f"depth image {rec.depth_path} is {depth.shape[1]}x{depth.shape[0]} but the "
                f"colour images are {W}x{H}"
            )
        if self._undistorter is not None:
            color = self._undistorter.color(color)
            depth = self._undistorter.depth(depth)
        pose = None if rec.T_world_cam is None else rec.T_world_cam.copy()
        return RGBDFrame(index % len(self), rec.timestamp_s, rec.name, color, depth, pose)

    def __iter__(self) -> Iterator[RGBDFrame]:
        for i in range(len(self)):
            yield self[i]

    def check_depth_scale(self, max_median_m: float = 20.0) -> None:
        """Refuse a sequence whose first frame's depth is implausible in metres.

        A wrong ``depth_scale`` shows as a median depth of millimetres or kilometres.
        """
        if not self._records:
            return
        rec = self._records[0]
        depth = read_depth(rec.depth_path, self.depth_scale)
        valid = depth[depth > 0]
        if valid.size == 0:
            return
        median = float(np.median(valid))
        if not 0.05 <= median <= max_median_m:
            raise DatasetError(
                f"depth scale looks wrong: the first frame's median depth is {median:.4g} m "
                f"at {self.depth_scale:g} units per metre; set dataset.depth_scale"
            )


def load_ground_truth(path: Path, what: str = "ground truth") -> Trajectory:
    """A TUM-format ground truth ready for interpolation (strictly increasing stamps).

    Real files are not always clean: the official fr3/walking_static ground truth
    repeats a timestamp. Repeated stamps keep their first pose (with the reader's
    warning); NaN rows are dropped.
    """
    traj, _ = read_trajectory(path, "tum", what)
    stamps, first = np.unique(traj.timestamps_s, return_index=True)
    return Trajectory(stamps, traj.T_world_cam[first])


def ground_truth_rows(
    path: Path, frame_timestamps_s: np.ndarray, margin_s: float = 1.0
) -> Trajectory:
    """The rows of the ground-truth file ``path`` within ``margin_s`` of the frames'
    time span, exactly as ``nid evaluate`` reads the file (repeated stamps kept), so
    that a copy of them evaluates as the file does."""
    traj, _ = read_trajectory(path, "tum", "ground truth")
    lo, hi = (
        float(np.min(frame_timestamps_s)) - margin_s,
        float(np.max(frame_timestamps_s)) + margin_s,
    )
    keep = (traj.timestamps_s >= lo) & (traj.timestamps_s <= hi)
    return Trajectory(traj.timestamps_s[keep], traj.T_world_cam[keep])


def select(
    records: list[FrameRecord], start: int, end: int | None, stride: int
) -> list[FrameRecord]:
    """``records[start:end:stride]`` with checked arguments."""
    if stride < 1:
        raise DatasetError(f"stride must be at least 1, got {stride}")
    if start < 0:
        raise DatasetError(f"start must be non-negative, got {start}")
    chosen = records[start:end:stride]
    if not chosen:
        raise DatasetError(
            f"no frames selected: the sequence has {len(records)} frames, "
            f"start={start} end={end} stride={stride}"
        )
    return chosen


@dataclass(frozen=True)
class DatasetLayout:
    """A folder layout ``nid preprocess`` reads: one per reader module (its ``LAYOUT``),
    listed in :data:`nidtools.datasets.LAYOUTS`."""

    name: str
    """``dataset.layout``'s value for it."""
    matches: Callable[[Path], bool]
    """Whether a folder is in this layout (auto-detection; layouts are tried in order)."""
    open: Callable[[Path, DatasetConfig], RGBDSequence]
    """The sequence of a folder in this layout, under ``dataset``'s selection."""
    expected: str
    """What such a folder holds, for the error on a folder of no known layout."""
    preset: Callable[[Path], str | None] = lambda root: None
    """The shipped config preset that fits a folder (``tum``, ``bonn``...), or None."""
