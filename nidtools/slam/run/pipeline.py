"""``nid slam``: ``frames.h5`` -> ``traj.txt`` + ``ckpt.pt`` + ``log.jsonl``.

* ``traj.txt`` (TUM format) grows by one line per tracked frame and is flushed at
  once, so a crash loses nothing already estimated; at the end it is replaced
  (atomically) by the final estimate, every frame relative to its keyframe's pose as
  the pose graph left it. Poses are camera-to-world in
  the ground truth's frame: the map's world *is* the ground truth's when the first
  frame has a pose; otherwise the first frame that has one anchors the output
  (frames before it are written once it is reached), and with no ground truth at all
  the first frame is the identity.
* ``ckpt.pt`` is written atomically every ``slam.checkpoint_every`` frames and at
  the end; ``resume`` continues from one. Tracking and mapping run in a fixed order
  with seeded generators, so an interrupted and resumed run gives the same
  trajectory and map as an uninterrupted one. The trajectory never depends on the
  thread count (tracking never reads the map); the map does only through the order of
  torch's parallel sums, so the same ``--threads`` gives the same map bit for bit
  (``deterministic`` adds torch's deterministic algorithms on top).
* ``log.jsonl``: one JSON record per frame (timings, losses, keyframes, skips),
  written once the frame's mapping round has run; a ``resumed_at_frame`` record where
  a resumed call begins and a closing ``run`` record per completed call (see
  :class:`_FrameLog`).

Threads: ``slam.threads`` (0: the cores this process may use). With two or more,
mapping runs in a process of its own beside tracking (threads - 1 torch threads; see
:mod:`nidtools.slam.mapping.map_server` for why a process and not a thread), and this
process tracks with one. With one, both run here, one after the other. The map
and the trajectory are the same with one thread or two. No other thread is started
(``inpainted.h5`` is deflated on the tracking thread) but, at ``slam.pace: realtime``,
the one that writes each periodic checkpoint behind tracking (:meth:`_SlamRun.checkpoint_behind`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import resource
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nidtools.artifacts.base import atomic_output, reference
from nidtools.artifacts.frames import FramesReader, FramesWriter, PreprocessedFrame
from nidtools.artifacts.lock import output_lock
from nidtools.artifacts.masks import MASKS_FILENAME, MasksWriter
from nidtools.artifacts.slam_log import LOG_FILENAME, drop_frames_from
from nidtools.camera import PinholeCamera
from nidtools.config import Config, config_to_yaml, preset_names
from nidtools.errors import ArtifactError, Interrupted, NidError, StopNow
from nidtools.geometry import invert_pose
from nidtools.progress import Progress
from nidtools.slam.mapping.map_server import MappingError, Reply, empty_map_state
from nidtools.slam.mapping.maps import with_map_config
from nidtools.slam.mapping.remote_map import keep_freed_memory
from nidtools.slam.run.checkpoint import (
    RESUMABLE_VERSION,
    checkpoint_frames,
    decode_state,
    keyframe_pixels,
    load_checkpoint,
    reader_fingerprint,
    save_checkpoint,
    slam_config_differences,
)
from nidtools.slam.run.observers import FrameObserver
from nidtools.slam.run.pace import FrameChoice, SensorClock
from nidtools.slam.state import MAP_STATE_KEYS, SystemState
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking.frame_result import FrameResult
from nidtools.threads import limit_threads, resolve_threads
from nidtools.trajectory import format_tum_line, format_tum_lines

log = logging.getLogger(__name__)

TRAJ_FILENAME = "traj.txt"
DROPPED = "dropped: delivered while tracking was busy (slam.pace: realtime)"
"""The ``skipped`` reason of a frame the realtime pace dropped."""
CKPT_FILENAME = "ckpt.pt"
GT_FILENAME = "groundtruth.txt"
_GT_HEADER = "# nid slam: ground truth of "


@dataclass
class SlamSummary:
    out_dir: Path
    frames: int
    tracked: int
    skipped: int
    keyframes: int
    seconds: float
    track_seconds: float
    map_seconds: float
    inpaint_seconds: float
    peak_rss_mb: float
    first_frame_s: float | None = None
    """From the start to the first frame tracked and its map built (or the resumed
    run's first frame), seconds."""
    mapping_peak_rss_mb: float = 0.0
    """Peak memory of the mapping process (0 when mapping ran in this one)."""
    map_wait_seconds: float = 0.0
    """Time tracking waited for the mapping process (0 when mapping ran in this one)."""
    resumed_from: int | None = None
    inpaint_filled_share: float | None = None
    """Mean share of the masked pixels inpainting filled, over frames with a mask."""
    skipped_reasons: dict[str, int] = field(default_factory=dict)
    lost: int = 0
    """Frames whose first estimate was not trusted (``slam.tracking.lost``) ..."""
    recovered: int = 0
    """... and of those, the ones another hypothesis tracked (the rest kept the motion
    model's guess and stayed out of the keyframes and the map)."""
    written: list[Path] = field(default_factory=list)
    """Every file this call wrote or rewrote, in the order the closing line lists them."""
    pace: str = "offline"
    rounds_dropped: int = 0
    """Mapping rounds the realtime pace dropped."""

    @property
    def dropped(self) -> int:
        """Frames the realtime pace dropped (counted among ``skipped``)."""
        return self.skipped_reasons.get(DROPPED, 0)

    def log_record(self) -> dict:
        """The figures of this call, as ``log.jsonl``'s closing ``run`` record."""
        return {
            "frames": self.frames,
            "tracked": self.tracked,
            "skipped": self.skipped,
            "skipped_reasons": self.skipped_reasons,
            "keyframes": self.keyframes,
            "lost": self.lost,
            "recovered": self.recovered,
            "resumed_from": self.resumed_from,
            "seconds": round(self.seconds, 3),
            "track_s": round(self.track_seconds, 3),
            "map_s": round(self.map_seconds, 3),
            "inpaint_s": round(self.inpaint_seconds, 3),
            "first_frame_s": None if self.first_frame_s is None else round(self.first_frame_s, 3),
            "peak_rss_mb": round(self.peak_rss_mb, 1),
            "mapping_peak_rss_mb": round(self.mapping_peak_rss_mb, 1),
            "map_wait_s": round(self.map_wait_seconds, 3),
            "pace": self.pace,
            "dropped": self.dropped,
            "rounds_dropped": self.rounds_dropped,
        }

    def lines(self) -> list[str]:
        n = max(self.tracked, 1)
        out = [
            f"tracked {self.tracked} of {self.frames} frames in {self.seconds:.1f} s "
            f"({self.seconds / max(self.tracked + self.skipped, 1):.2f} s per frame: tracking "
            f"{self.track_seconds / n:.2f}, mapping {self.map_seconds / n:.2f}"
            f"{' beside it' if self.mapping_peak_rss_mb else ''}); "
            f"{self.keyframes} keyframes; peak memory {self.peak_rss_mb:.0f} MB"
            + (
                f" (+ {self.mapping_peak_rss_mb:.0f} MB mapping process)"
                if self.mapping_peak_rss_mb
                else ""
            ),
        ]
        if self.lost:
            out.append(
                f"{self.lost} frames lost, {self.recovered} of them recovered"
                + (
                    f"; {self.lost - self.recovered} kept the motion model's guess, unmapped"
                    if self.lost > self.recovered
                    else ""
                )
            )
        if self.pace == "realtime":
            out.append(
                f"realtime pace: {self.dropped} of {self.frames} frames dropped while tracking "
                f"was busy, {self.rounds_dropped} mapping rounds dropped"
            )
        if self.first_frame_s is not None:
            out.append(f"first frame tracked and mapped {self.first_frame_s:.1f} s after the start")
        if self.inpaint_filled_share is not None:
            out.append(
                f"inpainting filled {100 * self.inpaint_filled_share:.0f}% of the masked pixels "
                f"on average ({self.inpaint_seconds / n:.3f} s per frame)"
            )
        if self.resumed_from is not None:
            out.append(f"resumed at frame {self.resumed_from}")
        if self.skipped:
            why = ", ".join(f"{k}: {v}" for k, v in self.skipped_reasons.items())
            out.append(f"skipped {self.skipped} frames ({why}); see {LOG_FILENAME}")
        written = self.written or [self.out_dir / n for n in (TRAJ_FILENAME, CKPT_FILENAME)]
        out.append("wrote " + ", ".join(str(p) for p in written))
        return out


class _TrajectoryWriter:
    """Appends TUM lines as frames are tracked, in the output frame."""

    def __init__(self, path: Path, header: str):
        self.path = path
        self._header = header
        with atomic_output(path) as tmp:
            tmp.write_text(header)
        self._fh = open(path, "a")

    def write(self, timestamp_s: float, T_out_cam: np.ndarray) -> None:
        if not np.all(np.isfinite(T_out_cam)):
            return  # a NaN never reaches the trajectory
        self._fh.write(format_tum_line(timestamp_s, T_out_cam) + "\n")
        self._fh.flush()

    def rewrite(self, lines: list[tuple[float, np.ndarray]]) -> None:
        """Replace the file atomically with these (timestamp, pose) lines, e.g. once
        the pose graph has moved the keyframes the earlier lines were relative to."""
        self._fh.close()
        kept = [(ts, T) for ts, T in lines if np.all(np.isfinite(T))]
        stamps, poses = np.array([ts for ts, _ in kept]), np.array([T for _, T in kept])
        body = "".join(line + "\n" for line in format_tum_lines(stamps, poses))
        with atomic_output(self.path) as tmp:
            tmp.write_text(self._header + body)
        self._fh = open(self.path, "a")

    def close(self) -> None:
        self._fh.close()


INPAINTED_FILENAME = "inpainted.h5"


def _inpainted_writer(out: Path, camera, config: Config, frames_path: Path):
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


def _inpainted_frame(frame: PreprocessedFrame, res: FrameResult, system: SlamSystem, T_out_world):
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


class _StopRequest:
    """While active, SIGINT and SIGTERM (what kill, Docker, SLURM and Snakemake send) ask
    the frame loop to stop at the next frame boundary and checkpoint; a second signal
    stops at once (KeyboardInterrupt). Only in the main thread, where Python allows
    signal handlers; elsewhere the signals keep their handlers."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}  # what signal.signal returned

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:
            raise StopNow(
                f"stopped at once by a second {signal.Signals(signum).name}: traj.txt and "
                "log.jsonl hold the frames tracked so far, ckpt.pt is the last periodic "
                "checkpoint (if any)",
                128 + signum,
            )
        self.signum = signum

    def __enter__(self) -> _StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _configure_torch(config: Config, deterministic: bool) -> int:
    """Set this process's threads; returns the threads slam may use."""
    threads = resolve_threads(config.slam.threads)
    # With two or more, mapping runs in a process of its own (threads - 1 torch
    # threads) and tracking here, whose own torch use is small.
    limit_threads(1 if threads >= 2 else threads)
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    return threads


def frames_presets(frames_path: Path) -> tuple[str, ...]:
    """The shipped presets ``nid preprocess`` used for a frames file (e.g. ``bonn``, whose
    ``slam`` section picks the front-end for that sensor), for a run given no config of
    its own; none if the file cannot say (:func:`run_slam` then reports its problem)."""
    try:
        with FramesReader(frames_path) as reader:
            used = reader.config_dict.get("presets") or []
    except NidError:
        return ()
    shipped = set(preset_names())
    return tuple(p for p in used if p in shipped)


@dataclass(frozen=True)
class RunPlan:
    """What a ``nid slam`` call works on, from what it was given (:func:`plan_run`)."""

    frames_path: Path
    out_dir: Path
    presets: tuple[str, ...]
    """Config presets or files to apply (none given: those preprocess used)."""
    base_config: Config | None
    """The config a resumed checkpoint stores, under the given presets and overrides
    (None: start from the defaults)."""


def plan_run(
    frames_path: Path | None,
    out_dir: Path | None,
    resume: Path | None,
    configs: tuple[str, ...] = (),
) -> RunPlan:
    """Fill in what a ``nid slam`` call left out: without ``--resume``, the output folder
    is the folder of FRAMES and the config the presets preprocess used for it; with
    ``--resume CKPT``, FRAMES is the file the checkpoint was made from (found relative to
    the checkpoint first, so a moved run folder still resumes), the folder is the
    checkpoint's, and the config is the one it stores (unless ``configs`` are given).

    Raises:
        ArtifactError: neither FRAMES nor a checkpoint, or a checkpoint whose frames
            file is neither beside it nor where it was.
    """
    if resume is None:
        if frames_path is None:
            raise ArtifactError(
                "give FRAMES (a frames.h5 from nid preprocess), or --resume CKPT to continue a run"
            )
        frames_path = Path(frames_path)
        presets = tuple(configs) or frames_presets(frames_path)
        return RunPlan(frames_path, Path(out_dir or frames_path.parent), presets, None)
    from nidtools.config import config_from_yaml

    resume = Path(resume)
    if frames_path is not None and configs:  # nothing to read from it here
        return RunPlan(Path(frames_path), Path(out_dir or resume.parent), tuple(configs), None)
    payload = load_checkpoint(resume)
    if frames_path is None:
        frames_path = checkpoint_frames(payload, resume)
        if frames_path is None:
            raise ArtifactError(
                f"checkpoint {resume} was made from {payload.get('frames_path', '?')}, which is "
                f"neither beside it nor at {payload.get('frames_path_absolute', 'its old place')}: "
                f"give the frames file, `nid slam FRAMES --resume {resume}`"
            )
    base = None if configs else config_from_yaml(payload["config_yaml"])
    return RunPlan(Path(frames_path), Path(out_dir or resume.parent), tuple(configs), base)


def resume_command(ckpt_path: Path, end: int | None = None) -> str:
    """The command that continues a run from ``ckpt_path`` (its frames file and folder
    come from the checkpoint), keeping the ``--end`` the run was given."""
    return f"nid slam --resume {ckpt_path}" + (f" --end {end}" if end is not None else "")


def _write_ground_truth(out: Path, reader: FramesReader, frames_path: Path) -> Path | None:
    """``groundtruth.txt`` beside ``traj.txt`` when the frames carry a ground truth (the
    dataset file's own rows where ``frames.h5`` stores them), so that ``nid evaluate
    traj.txt --gt groundtruth.txt`` works in the run folder. A file of that name that
    nid did not write (a dataset's own, when OUT is the dataset folder) is left alone."""
    from nidtools.trajectory import write_tum_trajectory

    gt = reader.ground_truth()
    path = out / GT_FILENAME
    if gt is None or (path.exists() and not _written_by_slam(path)):
        return None
    source = reference(frames_path, out)
    write_tum_trajectory(
        path, gt, f"{_GT_HEADER.removeprefix('# ')}{source}, camera-to-world, in its own frame"
    )
    return path


def _written_by_slam(path: Path) -> bool:
    try:
        with open(path) as fh:
            return fh.readline().startswith(_GT_HEADER)
    except (OSError, UnicodeDecodeError):
        return False


def _slam_camera(reader: FramesReader) -> PinholeCamera:
    """The frames' camera as slam models it: a pinhole (distortion ignored, with a warning)."""
    cam = reader.camera
    if cam.is_distorted:
        log.warning(
            "the frames are not undistorted; slam uses the pinhole model and ignores distortion"
        )
        cam = cam.undistorted()
    return cam


def _resumable_checkpoint(
    resume: Path, fingerprint: str, frames_path: Path, config: Config
) -> dict:
    """The checkpoint payload, once it is checked that it may be continued here; read
    before the slam system (and its mapping process) starts, so a refusal is immediate."""
    ckpt = load_checkpoint(resume)
    if int(ckpt["format_version"]) < RESUMABLE_VERSION:
        raise ArtifactError(
            f"checkpoint {resume} was written by an older nidtools (format version "
            f"{ckpt['format_version']}), whose state this one cannot continue; run "
            "slam afresh (extract-mesh and info still read it)"
        )
    if ckpt["frames_fingerprint"] != fingerprint:
        raise ArtifactError(
            f"checkpoint {resume} belongs to another sequence than {frames_path} "
            f"(it was made from {ckpt.get('frames_path', '?')})"
        )
    diffs = slam_config_differences(ckpt["config_yaml"], config)
    if diffs:
        raise ArtifactError(
            f"checkpoint {resume} was made with another slam config "
            f"({', '.join(diffs[:5])}{'...' if len(diffs) > 5 else ''} differ); "
            f"resume with the config it stores (`nid info --show-config {resume}` "
            "shows it) or start afresh"
        )
    return ckpt


def _keep_what_was_tracked(
    exc: MappingError,
    system: SlamSystem,
    checkpoint,
    saved_map: Path | None,
    config: Config,
    frame_out: _OutputFrame,
    reader: FramesReader,
    out: Path,
    end: int | None,
    signum: int | None,
) -> NidError:
    """After the mapping process failed: the trajectory and a checkpoint of every frame
    tracked, with the map of the newest checkpoint that has one (or none: a resume then
    rebuilds it from the keyframes); returns the error to raise, which says how to go on."""
    map_state = (
        {k: load_checkpoint(saved_map)["state"][k] for k in MAP_STATE_KEYS}
        if saved_map is not None and saved_map.is_file()
        else empty_map_state(config.slam)
    )
    frame_out.final(reader.timestamps_s, system.poses)
    checkpoint(map_state)
    tracked = len(system.poses)
    map_note = (
        f"the map as of the checkpoint before, {saved_map.name}"
        if map_state["map"] is not None and saved_map is not None
        else "no map yet: a resume rebuilds it from the keyframes"
    )
    message = (
        f"{exc}; the {tracked} frames tracked so far are in {out / TRAJ_FILENAME} and "
        f"{out / CKPT_FILENAME} ({map_note}): continue with "
        f"`{resume_command(out / CKPT_FILENAME, end)}`"
    )
    if signum is not None:  # asked to stop, and the mapping process did not answer
        return Interrupted(f"stopped by {signal.Signals(signum).name}: {message}", 128 + signum)
    return MappingError(message)


RUN_FILES = (TRAJ_FILENAME, LOG_FILENAME, CKPT_FILENAME, MASKS_FILENAME, INPAINTED_FILENAME)
"""What a slam run writes into its folder (and ``groundtruth.txt``, see
:func:`_write_ground_truth`)."""


def _clear_earlier_run(out: Path, overwrite: bool) -> None:
    """Refuse a folder that holds an earlier run, or (``overwrite``) remove that run's
    files first, so the folder never mixes two runs (a failed rerun included)."""
    earlier = [name for name in RUN_FILES if (out / name).exists()]
    if not earlier:
        return
    if not overwrite:
        raise ArtifactError(
            f"{out} holds an earlier run ({', '.join(earlier)}): pass --overwrite to replace "
            f"it, `{resume_command(out / CKPT_FILENAME)}` to continue it, or another -o"
        )
    if _written_by_slam(out / GT_FILENAME):
        earlier.append(GT_FILENAME)
    for name in earlier:
        try:
            (out / name).unlink()
        except OSError as exc:
            raise ArtifactError(f"cannot remove {out / name}: {exc.strerror}") from None


def _check_end(end: int | None, start: int, resume: Path | None) -> None:
    if end is not None and end <= start:
        raise ArtifactError(
            f"--end {end} is not past frame {start}, where {resume} stands; give a later --end"
            if resume is not None
            else f"--end {end}: nothing to do, give at least 1"
        )


@contextlib.contextmanager
def _open_trajectory(out: Path, frames_path: Path, anchor_frame: int | None):
    """``traj.txt`` with its header, open for appending (closed on exit)."""
    header = (
        f"# nid slam: camera-to-world poses of {reference(frames_path, out)}\n"
        f"# in the ground truth's frame"
        f"{f' (anchored at frame {anchor_frame})' if anchor_frame else ''}\n"
        "# timestamp tx ty tz qx qy qz qw\n"
    )
    try:
        traj = _TrajectoryWriter(out / TRAJ_FILENAME, header)
    except OSError as exc:
        raise ArtifactError(f"cannot write to {out}: {exc.strerror or exc}") from None
    try:
        yield traj
    finally:
        traj.close()


class _OutputFrame:
    """The output frame (the ground truth's) and the trajectory lines written in it.

    When the first frame has ground truth, the map's world is the output frame. Else
    the first tracked frame with ground truth anchors it: frames tracked before are
    held back until then, and written once it is known."""

    def __init__(self, traj: _TrajectoryWriter, anchor_frame: int | None, start: int, T_out_world):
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


class _FrameLog:
    """``log.jsonl``: one record per frame, in frame order, each written once its
    mapping round has run; a ``resumed_at_frame`` record where a resumed run begins
    (whose frames' older records are dropped first) and a ``run`` record at the end of
    each completed call (its figures: frames, seconds, peak memory)."""

    def __init__(self, path: Path, t_start: float, resumed_at: int | None):
        if resumed_at is not None:
            drop_frames_from(path, resumed_at)
        self._fh = open(path, "a" if resumed_at is not None else "w")
        if resumed_at is not None:
            self._fh.write(json.dumps({"resumed_at_frame": resumed_at}) + "\n")
        self._t_start = t_start
        self._unlogged: deque[FrameResult] = deque()

    def add(self, res: FrameResult) -> None:
        self._unlogged.append(res)

    def write_finished(self) -> float:
        """Write the records whose rounds are done; returns their mapping seconds.

        ``t_wall_s``: seconds from this run's start (a resume restarts it) until the
        frame was tracked and its mapping round done, so the last record over the
        frames it covers is the run's time per frame.
        """
        map_s = 0.0
        while self._unlogged and self._unlogged[0].finished:
            res = self._unlogged[0].finish()  # a mapping error leaves it for write_unfinished
            self._unlogged.popleft()
            map_s += res.seconds.get("map", 0.0)
            record = res.log_record()
            record["t_wall_s"] = round(time.perf_counter() - self._t_start, 3)
            self._fh.write(json.dumps(record) + "\n")
        self._fh.flush()
        return map_s

    def write_unfinished(self) -> None:
        """After a mapping failure: the records still waiting for their rounds, with
        ``map_failed`` and no mapping figures."""
        while self._unlogged:
            res = self._unlogged.popleft()
            res.map_reply = None
            record = res.log_record() | {"map_failed": True}
            record["t_wall_s"] = round(time.perf_counter() - self._t_start, 3)
            self._fh.write(json.dumps(record) + "\n")
        self._fh.flush()

    def write_run(self, summary: SlamSummary) -> None:
        self._fh.write(json.dumps({"run": summary.log_record()}) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


@dataclass
class _RunStats:
    """What the frame loop counts for the summary."""

    tracked: int = 0
    skipped: int = 0
    track_s: float = 0.0
    map_s: float = 0.0
    inpaint_s: float = 0.0
    fills: list[float] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    first_frame_s: float | None = None
    lost: int = 0
    recovered: int = 0

    def add(self, res: FrameResult, since_start_s: float) -> None:
        if self.first_frame_s is None and res.T_world_cam is not None:
            self.first_frame_s = since_start_s
        self.lost += bool(res.lost)
        self.recovered += bool(res.recovered)
        self.track_s += res.seconds.get("track", 0.0)
        self.inpaint_s += res.seconds.get("inpaint", 0.0)
        if res.inpainted is not None:
            self.fills.append(res.inpainted.filled_share)
        if res.T_world_cam is None:
            self.skipped += 1
            self.reasons[res.skipped] = self.reasons.get(res.skipped, 0) + 1
        else:
            self.tracked += 1

    def summary(
        self, out: Path, n: int, system: SlamSystem, t_start: float, resumed_from: int | None
    ) -> SlamSummary:
        """The call's summary (after ``system.close()``: the mapping process's peak)."""
        return SlamSummary(
            out_dir=out,
            frames=n,
            tracked=self.tracked,
            skipped=self.skipped,
            keyframes=len(system.keyframes),
            seconds=time.perf_counter() - t_start,
            first_frame_s=self.first_frame_s,
            track_seconds=self.track_s,
            map_seconds=self.map_s,
            inpaint_seconds=self.inpaint_s,
            inpaint_filled_share=float(np.mean(self.fills)) if self.fills else None,
            peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            mapping_peak_rss_mb=system.mapping_peak_rss_mb,
            map_wait_seconds=system.map_wait_seconds,
            resumed_from=resumed_from,
            skipped_reasons=self.reasons,
            lost=self.lost,
            recovered=self.recovered,
        )


class _FrameOutputs:
    """The optional per-frame outputs: ``inpainted.h5``, ``masks.h5``, and the callers'
    observers (a recording).

    Each is written under a temporary name and put in place by :meth:`commit`; an
    aborted run discards them (the callbacks registered on ``cleanup``)."""

    def __init__(
        self,
        out: Path,
        cam: PinholeCamera,
        config: Config,
        frames_path: Path,
        cleanup: contextlib.ExitStack,
        save_inpainted: bool,
        save_masks: bool,
        observers: Sequence[FrameObserver],
    ):
        self.inpainted = (
            _inpainted_writer(out, cam, config, frames_path) if save_inpainted else None
        )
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
            self.inpainted.append(_inpainted_frame(frame, res, system, T_out_world))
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


@dataclass
class _Sequence:
    """The frames file as slam sees it: its camera, fingerprint and ground truth."""

    reader: FramesReader
    path: Path
    camera: PinholeCamera
    fingerprint: str
    anchor_frame: int | None
    """The first frame with ground truth (None: none has it)."""

    @classmethod
    def open(cls, reader: FramesReader, path: Path) -> _Sequence:
        n = len(reader)
        if n == 0:
            raise ArtifactError(f"{path} holds no frames")
        cam = _slam_camera(reader)
        fingerprint = reader_fingerprint(reader)  # (undistorting keeps the image size)
        has_gt = reader.has_gt
        return cls(reader, path, cam, fingerprint, int(np.argmax(has_gt)) if has_gt.any() else None)


class _SlamRun:
    """One ``nid slam`` call once its inputs are checked: the system, its files and the
    frame loop (:func:`run_slam` opens, runs and closes it)."""

    def __init__(
        self,
        seq: _Sequence,
        out: Path,
        config: Config,
        system: SlamSystem,
        cleanup: contextlib.ExitStack,
        stop: _StopRequest,
        resume: Path | None,
        start: int,
        T_out_world: np.ndarray,
        t_start: float,
    ):
        self.seq, self.out, self.config, self.system = seq, out, config, system
        self.stop, self.resume, self.start, self.t_start = stop, resume, start, t_start
        reader = seq.reader
        self.traj = cleanup.enter_context(_open_trajectory(out, seq.path, seq.anchor_frame))
        self.gt_written = _write_ground_truth(out, reader, seq.path)
        self.frame_out = _OutputFrame(self.traj, seq.anchor_frame, self.start, T_out_world)
        for i, T in system.poses.items():  # a resumed run rewrites what the checkpoint knew
            self.traj.write(float(reader.timestamps_s[i]), T_out_world @ T)
        resumed_at = self.start if resume is not None else None
        self.frame_log = _FrameLog(out / LOG_FILENAME, t_start, resumed_at)
        cleanup.callback(self.frame_log.close)
        self.stats = _RunStats()
        self.ckpt_path = out / CKPT_FILENAME
        self.saved_map = resume
        """The newest checkpoint holding this run's map, if any."""
        self._later: tuple[SystemState, Reply[dict], np.ndarray] | None = None
        """A realtime checkpoint waiting for its map (:meth:`checkpoint_behind`)."""
        self._writer: threading.Thread | None = None
        self._writer_error: BaseException | None = None
        self.clock: Callable[[np.ndarray, int], SensorClock | FrameChoice] = SensorClock
        """Makes ``slam.pace: realtime``'s clock (a :class:`FrameChoice` to replay)."""

    def checkpoint(self, map_state: dict | None = None) -> None:
        """Write ckpt.pt now (after any checkpoint still being written behind tracking)."""
        self._join_writer()
        self._later = None  # this one is newer
        state = self.system.state(map_state)
        self._save(state, self.frame_out.T_out_world, has_map=map_state is None)

    def _save(self, state: SystemState, T_out_world: np.ndarray, has_map: bool) -> None:
        s = self.seq
        save_checkpoint(
            self.ckpt_path, state, self.config, s.fingerprint, T_out_world, s.path, s.camera
        )
        if has_map:
            self.saved_map = self.ckpt_path

    def checkpoint_behind(self) -> None:
        """A periodic checkpoint that does not stop tracking, nor mapping with it: the
        tracking side is taken now, the map's state when it arrives (:meth:`poll_behind`;
        the same entries as :meth:`checkpoint`'s, taken after the same rounds), and the
        file is written by a thread; one is skipped while the one before is still on its
        way.

        ``slam.pace: realtime``: waiting for the map's state and writing it (0.3-0.45 s for
        fr1/rpy's map, measured) stopped the camera's frames for as long: 14 frames dropped
        at once on fr1/rpy first 200, which lost the track for good (ATE 180 cm; 1.81 cm
        with no checkpoint in the run). Offline with a mapping process of its own, that
        wait left the mapping process, which sets the pace, idle for as long: fr1/rpy
        first 200 took 19.6-20.1 s with its three periodic checkpoints against 17.7-18.9
        s with none; written behind, the mapping process's idle time went 3.3-3.7 ->
        2.0-2.1 s there, 2.2-2.6 -> 1.6 s from 600, 4.2-4.7 -> 2.4-3.2 s in the
        synthetic hand-held room and 8.7-9.6 -> 3.7-4.0 s on the synthetic loop
        (2026-12-22, alternating).
        Mapping here (one thread), the file is written in turn: a thread would only share
        the core."""
        if self._later is not None or (self._writer is not None and self._writer.is_alive()):
            return
        self._raise_writer_error()
        state, reply = self.system.state_later()
        self._later = (state, reply, self.frame_out.T_out_world.copy())

    def poll_behind(self) -> None:
        """Start writing the waiting checkpoint once its map has arrived (a failed mapping
        process raises here, as in any wait for it)."""
        if self._later is None or not self._later[1].done:
            self._raise_writer_error()
            return
        state, reply, T_out_world = self._later
        self._later = None
        state.map = reply.result()

        def write() -> None:
            try:
                self._save(state, T_out_world, has_map=True)
            except BaseException as exc:  # raised in the frame loop, at the next poll
                self._writer_error = exc

        self._writer = threading.Thread(target=write, name="nid-checkpoint")
        self._writer.start()

    def _join_writer(self) -> None:
        if self._writer is not None:
            self._writer.join()
            self._writer = None
        self._raise_writer_error()

    def _raise_writer_error(self) -> None:
        if self._writer_error is not None:
            error, self._writer_error = self._writer_error, None
            raise error

    def frames(self, end: int, bar: Progress, outputs: _FrameOutputs) -> int | None:
        """Frames ``start`` to ``end`` and, at the sequence's end, the final mapping pass;
        returns the frame after which a stop request stopped the loop, or None."""
        system, stats, every = self.system, self.stats, max(self.config.slam.checkpoint_every, 1)
        reader = self.seq.reader
        realtime = self.config.slam.pace == "realtime"
        behind = realtime or system.maps_in_background  # see checkpoint_behind
        clock: SensorClock | FrameChoice | None = None
        stopped_after = None
        i = self.start
        while i < end:
            frame = reader.read(i, raw=False)  # what slam reads, no more
            res = system.process(frame, late=clock is not None and clock.latest() > i)
            stats.add(res, time.perf_counter() - self.t_start)
            self.frame_log.add(res)
            if res.T_world_cam is not None:
                outputs.tracked(frame, res, system, self.frame_out.T_out_world)
                if self.frame_out.tracked(frame, res.T_world_cam):
                    outputs.set_output_frame(self.frame_out.T_out_world)
            bar.update()
            if realtime and clock is None:  # the sensor starts once the first frame is done
                clock = self.clock(reader.timestamps_s, i)
            nxt = i + 1 if clock is None else clock.next_frame(i, end)
            for k in range(i + 1, nxt):  # delivered while tracking was busy: dropped
                dropped = FrameResult(k, float(reader.timestamps_s[k]), None, skipped=DROPPED)
                stats.add(dropped, time.perf_counter() - self.t_start)
                self.frame_log.add(dropped)
                bar.update()
            if stats.tracked:
                bar.set_postfix_str(f"fps={bar.n / max(bar.elapsed_s, 1e-9):.2f}")
            if nxt // every > i // every:  # a multiple of checkpoint_every passed
                if behind:
                    self.checkpoint_behind()
                else:
                    self.checkpoint()
            if behind:
                self.poll_behind()
            stats.map_s += self.frame_log.write_finished()
            if self.stop.signum is not None:
                stopped_after = i + 1  # a frame boundary: checkpoint and stop
                break
            i = nxt
        complete = end == len(self.seq.reader) and stopped_after is None
        if complete:
            system.finish_tracking()
        final = system.finish_map() if complete else None
        # Waited for here, where a failing mapping process is reported as such (a stop
        # request included), not in the checkpoint after.
        system.drain()
        stats.map_s += self.frame_log.write_finished()
        if final is not None:
            stats.map_s += final.result().seconds
        return stopped_after

    def mapping_failed(self, exc: MappingError, end_given: int | None) -> NidError:
        """The error to raise after the mapping process failed, once what was tracked is
        kept (:func:`_keep_what_was_tracked`)."""
        self.frame_log.write_unfinished()
        return _keep_what_was_tracked(
            exc, self.system, self.checkpoint, self.saved_map, self.config, self.frame_out,
            self.seq.reader, self.out, end_given, self.stop.signum,
        )  # fmt: skip

    def close(self, stopped_after: int | None, outputs: _FrameOutputs, end_given) -> SlamSummary:
        """The final trajectory, outputs and checkpoint; the summary (or the stop's error)."""
        self.frame_out.final(self.seq.reader.timestamps_s, self.system.poses)
        extra = outputs.commit(stopped_after is None, self.system)
        self.checkpoint()
        if stopped_after is not None:
            assert self.stop.signum is not None
            raise Interrupted(
                f"stopped by {signal.Signals(self.stop.signum).name} after frame "
                f"{stopped_after} of {len(self.seq.reader)}; the checkpoint is written: "
                f"continue with `{resume_command(self.ckpt_path, end_given)}`",
                128 + self.stop.signum,
            )
        self.system.close()  # the mapping process reports its peak memory as it exits
        resumed = self.start if self.resume is not None else None
        summary = self.stats.summary(
            self.out, len(self.seq.reader), self.system, self.t_start, resumed
        )
        summary.pace = self.config.slam.pace
        summary.rounds_dropped = self.system.rounds_dropped
        gt = [self.gt_written] if self.gt_written else []
        summary.written = [
            self.out / TRAJ_FILENAME, self.ckpt_path, self.out / LOG_FILENAME, *gt, *extra,
        ]  # fmt: skip
        self.frame_log.write_run(summary)
        return summary


def _start_system(
    seq: _Sequence,
    config: Config,
    threads: int,
    ckpt: dict | None,
    stop: _StopRequest,
    map_progress: Callable[[int, int], None],
    cleanup: contextlib.ExitStack,
) -> tuple[SlamSystem, np.ndarray]:
    """The slam system (its mapping process started), restored from ``ckpt`` if given;
    returns it and the output frame (``T_out_world``)."""
    system = SlamSystem(
        seq.camera,
        config.slam,
        mapping_process=threads >= 2,
        mapping_threads=max(threads - 1, 1),
        stop_requested=lambda: stop.signum is not None,
        map_progress=map_progress,
    )
    cleanup.callback(system.close)
    if ckpt is None:
        return system, np.eye(4)
    system.restore(decode_state(ckpt["state"], keyframe_pixels(seq.reader)))
    return system, ckpt["T_out_world"].numpy()


def _open_run(
    reader: FramesReader,
    frames_path: Path,
    out: Path,
    config: Config,
    threads: int,
    resume: Path | None,
    overwrite: bool,
    end: int | None,
    progress: bool,
    cleanup: contextlib.ExitStack,
    t_start: float,
) -> tuple[_SlamRun, Progress, int]:
    """Check the inputs and the output folder (locked, cleared of an earlier run unless
    resuming), start the system (restored from ``resume``) and the run's files; returns
    the run, its progress bar and the frame to stop before."""
    cleanup.enter_context(output_lock(out, "nid slam"))
    if resume is None:
        _clear_earlier_run(out, overwrite)
    seq = _Sequence.open(reader, frames_path)
    ckpt = None
    if resume is not None:
        ckpt = _resumable_checkpoint(resume, seq.fingerprint, seq.path, config)
    stop = cleanup.enter_context(_StopRequest())
    bar: Progress | None = None

    def first_map_progress(done: int, total: int) -> None:
        if bar is not None:
            bar.set_postfix_str(f"building the map {done}/{total}")

    system, T_out_world = _start_system(
        seq, config, threads, ckpt, stop, first_map_progress, cleanup
    )
    del ckpt  # the state now lives in the system
    start = system.next_frame if resume is not None else 0
    _check_end(end, start, resume)
    last = len(reader) if end is None else min(len(reader), end)
    bar = cleanup.enter_context(Progress(last - start, "slam", "frame", enabled=progress))
    if system.maps_in_background and not system.has_map:
        bar.set_postfix_str("starting the mapping process")
    run = _SlamRun(seq, out, config, system, cleanup, stop, resume, start, T_out_world, t_start)
    return run, bar, last


def run_slam(
    frames_path: Path,
    out_dir: Path,
    config: Config,
    resume: Path | None = None,
    deterministic: bool = False,
    progress: bool = True,
    overwrite: bool = False,
    end: int | None = None,
    save_inpainted: bool = False,
    save_masks: bool = False,
    observers: Sequence[FrameObserver] = (),
    frame_choice: FrameChoice | None = None,
) -> SlamSummary:
    """Run tracking and mapping over a frames artifact.

    Args:
        frames_path: ``frames.h5`` from ``nid preprocess``.
        out_dir: where ``traj.txt``, ``ckpt.pt`` and ``log.jsonl`` go.
        resume: a checkpoint of the same sequence and config to continue from.
        overwrite: replace an earlier run in ``out_dir`` (see :func:`_clear_earlier_run`);
            without it, and without ``resume``, such a folder is refused.
        deterministic: deterministic torch algorithms (a run is reproducible without
            it; see :func:`_configure_torch`).
        end: one past the last frame to process, as ``dataset.end`` in preprocess (then
            checkpoint and return); a resumed run goes on from its checkpoint to it.
        save_inpainted: also write ``inpainted.h5`` (see :func:`_inpainted_writer`).
        save_masks: also write ``masks.h5``, the dynamic masks used for the frames of
            this call (segmenter and motion parts apart; :mod:`nidtools.artifacts.masks`).
        observers: watch every tracked frame and commit their own files with the run's
            (:class:`~nidtools.slam.run.observers.FrameObserver`: ``nid slam --record``'s
            recording); their files are listed in the summary's ``written``.
        frame_choice: with ``slam.pace: realtime``, the frames to track, fixed in
            advance instead of by the sensor's clock (a replay, ``bench/bench_drops.py``).

    Raises:
        ArtifactError: unreadable or foreign frames file or checkpoint, a checkpoint
            of another sequence or config, an output folder that cannot be written.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    config = with_map_config(config)  # stored with the map kind's every key
    threads = _configure_torch(config, deterministic)
    keep_freed_memory()
    with FramesReader(frames_path) as reader, contextlib.ExitStack() as cleanup:
        run, bar, last = _open_run(
            reader, Path(frames_path), out, config, threads, resume, overwrite, end, progress,
            cleanup, t_start,
        )  # fmt: skip
        outputs = _FrameOutputs(
            out, run.seq.camera, config, run.seq.path, cleanup, save_inpainted, save_masks,
            observers,
        )  # fmt: skip
        outputs.start(run.seq.camera, run.frame_out.T_out_world)
        run.system.inpaint_every_frame = outputs.shows_inpainted
        if frame_choice is not None:
            run.clock = frame_choice
        try:
            stopped_after = run.frames(last, bar, outputs)
            # The last checkpoint asks the mapping process for its map: it can fail
            # there too (out of memory for the state it sends, once every frame is in).
            return run.close(stopped_after, outputs, end)
        except MappingError as exc:
            bar.close()
            raise run.mapping_failed(exc, end) from None
