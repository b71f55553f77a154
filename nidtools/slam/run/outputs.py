"""What a slam run writes as it goes: ``traj.txt`` (in the output frame, anchored at the
first frame with ground truth), ``groundtruth.txt`` beside it, and the optional
``inpainted.h5``, ``masks.h5`` and observers' files, put in place when the run ends."""

from __future__ import annotations

import contextlib
import errno
import logging
import os
from pathlib import Path

import numpy as np

from nidtools.artifacts.base import atomic_output, reference
from nidtools.artifacts.frames import FramesReader, FramesWriter, PreprocessedFrame
from nidtools.artifacts.masks import MASKS_FILENAME, MasksWriter
from nidtools.camera import PinholeCamera
from nidtools.config import Config, config_to_yaml
from nidtools.errors import ArtifactError
from nidtools.geometry import invert_pose
from nidtools.slam.run.request import SlamRequest
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking.frame_result import FrameResult
from nidtools.trajectory import format_tum_line, format_tum_lines

log = logging.getLogger(__name__)


TRAJ_FILENAME = "traj.txt"
CKPT_FILENAME = "ckpt.pt"
GT_FILENAME = "groundtruth.txt"
GT_HEADER = "# nid slam: ground truth of "


class TrajectoryWriter:
    """Appends TUM lines as frames are tracked, in the output frame; each line goes in one
    unbuffered write and a failed one (a full disk) is cut back off, so the file only
    ever holds whole rows."""

    def __init__(self, path: Path, header: str):
        self.path = path
        self._header = header
        with atomic_output(path) as tmp:
            tmp.write_text(header)
        self._fd = self._open()

    def _open(self) -> int:
        return os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def write(self, timestamp_s: float, T_out_cam: np.ndarray) -> None:
        if not np.all(np.isfinite(T_out_cam)):
            return  # a NaN never reaches the trajectory
        row = (format_tum_line(timestamp_s, T_out_cam) + "\n").encode()
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            written = os.write(self._fd, row)
            if written != len(row):  # a short write: the disk is full
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, end)  # back to the last whole row
            raise ArtifactError(
                f"cannot write {self.path}: {exc.strerror or exc}; it holds whole rows up "
                "to the last frame written"
            ) from None

    def rewrite(self, lines: list[tuple[float, np.ndarray]]) -> None:
        """Replace the file atomically with these (timestamp, pose) lines, e.g. once
        the pose graph has moved the keyframes the earlier lines were relative to."""
        self.close()
        kept = [(ts, T) for ts, T in lines if np.all(np.isfinite(T))]
        stamps, poses = np.array([ts for ts, _ in kept]), np.array([T for _, T in kept])
        body = "".join(line + "\n" for line in format_tum_lines(stamps, poses))
        with atomic_output(self.path) as tmp:
            tmp.write_text(self._header + body)
        self._fd = self._open()

    def close(self) -> None:
        if self._fd >= 0:  # once: a closed descriptor's number may be another file's
            fd, self._fd = self._fd, -1
            with contextlib.suppress(OSError):
                os.close(fd)


INPAINTED_FILENAME = "inpainted.h5"


def inpainted_writer(out: Path, camera, config: Config, frames_path: Path):
    """``inpainted.h5``: a frames artifact of the repaired frames, for inspection.

    Per frame: ``color`` and ``depth`` after inpainting, ``depth_raw`` the static depth
    before it, ``mask_raw`` the dynamic mask, ``mask`` the part of it no keyframe could
    fill, and ``T_world_cam`` the *estimated* pose (output frame), not ground truth.
    """
    attrs = {
        "config_yaml": config_to_yaml(config),
        "content": "inpainted",
        "poses": "estimated",
        "source": reference(frames_path, out),
    }
    # Deflated on the tracking thread (workers=0): tracking and the mapping process
    # already hold slam's thread budget.
    return FramesWriter(out / INPAINTED_FILENAME, camera, attrs, compression=1, workers=0)


def inpainted_frame(frame: PreprocessedFrame, res: FrameResult, system: SlamSystem, T_out_world):
    mask = res.mask if res.mask is not None else np.zeros(frame.depth_m.shape, dtype=bool)
    static = np.where(mask, np.float32(0), system.static_depth(frame))
    rep = res.inpainted
    color = frame.color_rgb if rep is None else rep.color_rgb
    depth = static if rep is None else rep.depth_m
    unfilled = mask if rep is None else (mask & ~rep.filled)
    return PreprocessedFrame(
        frame.index,
        frame.timestamp_s,
        frame.name,
        color,
        static,
        depth,
        mask,
        unfilled,
        T_out_world @ res.T_world_cam,
        frame.detections,
    )


def write_ground_truth(out: Path, reader: FramesReader, frames_path: Path) -> Path | None:
    """``groundtruth.txt`` beside ``traj.txt`` when the frames carry a ground truth (the
    dataset file's own rows where ``frames.h5`` stores them), so that ``nid evaluate
    traj.txt --gt groundtruth.txt`` works in the run folder. A file of that name that
    nid did not write (a dataset's own, when OUT is the dataset folder) is left alone."""
    from nidtools.trajectory import write_tum_trajectory

    gt = reader.ground_truth()
    path = out / GT_FILENAME
    if gt is None or (path.exists() and not written_by_slam(path)):
        return None
    source = reference(frames_path, out)
    write_tum_trajectory(
        path, gt, f"{GT_HEADER.removeprefix('# ')}{source}, camera-to-world, in its own frame"
    )
    return path


def written_by_slam(path: Path) -> bool:
    try:
        with open(path) as fh:
            return fh.readline().startswith(GT_HEADER)
    except (OSError, UnicodeDecodeError):
        return False


@contextlib.contextmanager
def open_trajectory(out: Path, frames_path: Path, anchor_frame: int | None):
    """``traj.txt`` with its header, open for appending (closed on exit)."""
    header = (
        f"# nid slam: camera-to-world poses of {reference(frames_path, out)}\n"
        f"# in the ground truth's frame"
        f"{f' (anchored at frame {anchor_frame})' if anchor_frame else ''}\n"
        "# timestamp tx ty tz qx qy qz qw\n"
    )
    try:
        traj = TrajectoryWriter(out / TRAJ_FILENAME, header)
    except OSError as exc:
        raise ArtifactError(f"cannot write to {out}: {exc.strerror or exc}") from None
    try:
        yield traj
    finally:
        traj.close()


class OutputFrame:
    """The output frame (the ground truth's) and the trajectory lines written in it.

    When the first frame has ground truth, the map's world is the output frame. Else
    the first tracked frame with ground truth anchors it: frames tracked before are
    held back until then, and written once it is known."""

    def __init__(self, traj: TrajectoryWriter, anchor_frame: int | None, start: int, T_out_world):
        self.traj = traj
        self.T_out_world = T_out_world
        self.anchored = anchor_frame is None or anchor_frame == 0 or start > anchor_frame
        self._pending: list[tuple[float, np.ndarray]] = []

    def tracked(self, frame: PreprocessedFrame, T_world_cam: np.ndarray) -> bool:
        """Write (or hold back) a tracked frame's line; True if it anchored the frame."""
        anchored_now = False
        if not self.anchored:
            if frame.T_world_cam is not None:
                # Output frame: the ground truth's, fixed at its first pose.
                self.T_out_world = frame.T_world_cam @ invert_pose(T_world_cam)
                for ts, T in self._pending:
                    self.traj.write(ts, self.T_out_world @ T)
                self._pending.clear()
                self.anchored = anchored_now = True
            else:
                self._pending.append((frame.timestamp_s, T_world_cam))
        if self.anchored:
            self.traj.write(frame.timestamp_s, self.T_out_world @ T_world_cam)
        return anchored_now

    def final(self, timestamps_s: np.ndarray, poses: dict[int, np.ndarray]) -> None:
        """Replace the lines with the final estimate (every frame relative to its
        keyframe's refined pose); with no ground truth reached, in the map's frame."""
        self._pending.clear()
        self.traj.rewrite(
            [(float(timestamps_s[i]), self.T_out_world @ T) for i, T in poses.items()]
        )


class FrameOutputs:
    """The optional per-frame outputs: ``inpainted.h5``, ``masks.h5``, and the callers'
    observers (a recording).

    Each is written under a temporary name and put in place by :meth:`commit`; an
    aborted run discards them (the callbacks registered on ``cleanup``)."""

    def __init__(self, req: SlamRequest, cam: PinholeCamera, cleanup: contextlib.ExitStack):
        out, config, frames_path = req.out_dir, req.config, req.frames_path
        save_inpainted, save_masks, observers = req.save_inpainted, req.save_masks, req.observers
        self.inpainted = inpainted_writer(out, cam, config, frames_path) if save_inpainted else None
        if self.inpainted is not None:
            cleanup.callback(self.inpainted.discard)  # a no-op after commit
        self.masks = None
        if save_masks:
            self.masks = MasksWriter(
                out / MASKS_FILENAME,
                cam.width,
                cam.height,
                {"config_yaml": config_to_yaml(config), "source": reference(frames_path, out)},
            )
            cleanup.callback(self.masks.discard)  # a no-op after commit
        self.observers = list(observers)
        for obs in self.observers:
            cleanup.callback(obs.abort)  # a no-op after finish

    @property
    def shows_inpainted(self) -> bool:
        """Whether every frame's repair is saved or shown, not only the mapped ones'."""
        return self.inpainted is not None or bool(self.observers)

    def start(self, cam: PinholeCamera, T_out_world: np.ndarray) -> None:
        for obs in self.observers:
            obs.start(cam, T_out_world)

    def set_output_frame(self, T_out_world: np.ndarray) -> None:
        for obs in self.observers:
            obs.output_frame(T_out_world)

    def tracked(
        self, frame: PreprocessedFrame, res: FrameResult, system: SlamSystem, T_out_world
    ) -> None:
        """A tracked frame's outputs (``inpainted.h5`` poses in the output frame as it
        stands: the identity until the ground truth anchors it)."""
        if self.inpainted is not None:
            self.inpainted.append(inpainted_frame(frame, res, system, T_out_world))
        if self.masks is not None:
            self.masks.append(frame.index, system.dynamic_mask(frame), res.mask)
        for obs in self.observers:
            obs.frame(frame, res, system.keyframes)

    def commit(self, complete: bool, system: SlamSystem) -> list[Path]:
        """Put the outputs in place and return their paths; ``inpainted.h5`` only when
        every frame was done (``complete``); masks and observers cover the frames this
        call did."""
        written = []
        if self.inpainted is not None and complete:
            self.inpainted.commit()
            written.append(self.inpainted.path)
        if self.masks is not None:
            self.masks.commit()
            written.append(self.masks.path)
        for obs in self.observers:
            written.extend(obs.finish(system.keyframes))
        return written
