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
  :class:`~nidtools.slam.run.records.FrameLog`).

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
import dataclasses
import logging
import signal
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nidtools.artifacts.frames import FramesReader
from nidtools.artifacts.lock import output_lock
from nidtools.artifacts.slam_log import LOG_FILENAME
from nidtools.config import Config
from nidtools.errors import Interrupted, NidError, StopNow
from nidtools.progress import Progress
from nidtools.slam.mapping.map_server import MappingError, Reply, empty_map_state
from nidtools.slam.mapping.maps import with_map_config
from nidtools.slam.mapping.remote_map import keep_freed_memory
from nidtools.slam.run.checkpoint import (
    decode_state,
    keyframe_pixels,
    load_checkpoint,
    save_checkpoint,
)
from nidtools.slam.run.observers import FrameObserver
from nidtools.slam.run.outputs import (
    CKPT_FILENAME,
    TRAJ_FILENAME,
    FrameOutputs,
    OutputFrame,
    open_trajectory,
    write_ground_truth,
)
from nidtools.slam.run.pace import FrameChoice, SensorClock
from nidtools.slam.run.plan import (
    SlamSequence,
    check_end,
    check_run_folder,
    clear_earlier_run,
    resumable_checkpoint,
    resume_command,
)
from nidtools.slam.run.records import DROPPED, FrameLog, RunStats, SlamSummary
from nidtools.slam.run.request import SlamRequest
from nidtools.slam.state import MAP_STATE_KEYS, SystemState
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking.frame_result import FrameResult
from nidtools.threads import limit_threads, resolve_threads

log = logging.getLogger(__name__)


class _StopRequest:
    """While active, SIGINT and SIGTERM (what kill, Docker, SLURM and Snakemake send) ask
    the frame loop to stop at the next frame boundary and checkpoint; a second signal
    stops at once (KeyboardInterrupt). Only in the main thread, where Python allows
    signal handlers; elsewhere the signals keep their handlers."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, ckpt_path: Path | None = None):
        self.signum: int | None = None
        self.ckpt_path = ckpt_path
        self._previous: dict[int, Any] = {}  # what signal.signal returned

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:
            ckpt = self.ckpt_path
            after = (
                f"{ckpt} is the last periodic checkpoint: `{resume_command(ckpt)}` goes on"
                if ckpt is not None and ckpt.is_file()
                else "no checkpoint was written yet: rerun with --overwrite"
            )
            raise StopNow(
                f"stopped at once by a second {signal.Signals(signum).name}: traj.txt and "
                f"log.jsonl hold the frames tracked so far; {after}",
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


class _SlamRun:
    """One ``nid slam`` call once its inputs are checked: the system, its files and the
    frame loop (:func:`run_slam` opens, runs and closes it)."""

    def __init__(
        self,
        req: SlamRequest,
        seq: SlamSequence,
        system: SlamSystem,
        stop: _StopRequest,
        start: int,
        T_out_world: np.ndarray,
        cleanup: contextlib.ExitStack,
        t_start: float,
    ):
        self.req, self.seq, self.system, self.stop, self.start = req, seq, system, stop, start
        self.out, self.config, self.resume = req.out_dir, req.config, req.resume
        self.t_start = t_start
        out, resume = self.out, self.resume
        reader = seq.reader
        self.traj = cleanup.enter_context(open_trajectory(out, seq.path, seq.anchor_frame))
        self.gt_written = write_ground_truth(out, reader, seq.path)
        self.frame_out = OutputFrame(self.traj, seq.anchor_frame, self.start, T_out_world)
        for i, T in system.poses.items():  # a resumed run rewrites what the checkpoint knew
            self.traj.write(float(reader.timestamps_s[i]), T_out_world @ T)
        resumed_at = self.start if resume is not None else None
        self.frame_log = FrameLog(out / LOG_FILENAME, t_start, resumed_at)
        cleanup.callback(self.frame_log.close)
        self.stats = RunStats()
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

    def frames(self, end: int, bar: Progress, outputs: FrameOutputs) -> int | None:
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

    def mapping_failed(self, exc: MappingError) -> NidError:
        """The error to raise after the mapping process failed, once what was tracked is
        kept (:meth:`keep_what_was_tracked`)."""
        self.frame_log.write_unfinished()
        return self.keep_what_was_tracked(exc)

    def keep_what_was_tracked(self, exc: MappingError) -> NidError:
        """After the mapping process failed: the trajectory and a checkpoint of every frame
        tracked, with the map of the newest checkpoint that has one (or none: a resume then
        rebuilds it from the keyframes); returns the error to raise, which says how to go on."""
        map_state = (
            {k: load_checkpoint(self.saved_map)["state"][k] for k in MAP_STATE_KEYS}
            if self.saved_map is not None and self.saved_map.is_file()
            else empty_map_state(self.config.slam)
        )
        self.frame_out.final(self.seq.reader.timestamps_s, self.system.poses)
        self.checkpoint(map_state)
        tracked = len(self.system.poses)
        map_note = (
            f"the map as of the checkpoint before, {self.saved_map.name}"
            if map_state["map"] is not None and self.saved_map is not None
            else "no map yet: a resume rebuilds it from the keyframes"
        )
        message = (
            f"{exc}; the {tracked} frames tracked so far are in {self.out / TRAJ_FILENAME} and "
            f"{self.out / CKPT_FILENAME} ({map_note}): continue with "
            f"`{resume_command(self.out / CKPT_FILENAME, self.req.end)}`"
        )
        if (signum := self.stop.signum) is not None:  # a stop asked, and mapping did not answer
            return Interrupted(f"stopped by {signal.Signals(signum).name}: {message}", 128 + signum)
        return MappingError(message)

    def close(self, stopped_after: int | None, outputs: FrameOutputs) -> SlamSummary:
        """The final trajectory, outputs and checkpoint; the summary (or the stop's error)."""
        self.frame_out.final(self.seq.reader.timestamps_s, self.system.poses)
        extra = outputs.commit(stopped_after is None, self.system)
        self.checkpoint()
        if stopped_after is not None:
            assert self.stop.signum is not None
            raise Interrupted(
                f"stopped by {signal.Signals(self.stop.signum).name} after frame "
                f"{stopped_after} of {len(self.seq.reader)}; the checkpoint is written: "
                f"continue with `{resume_command(self.ckpt_path, self.req.end)}`",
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
    seq: SlamSequence,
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
    req: SlamRequest,
    reader: FramesReader,
    threads: int,
    cleanup: contextlib.ExitStack,
    t_start: float,
) -> tuple[_SlamRun, Progress, int]:
    """Check the inputs and the output folder (locked, cleared of an earlier run unless
    resuming), start the system (restored from ``req.resume``) and the run's files;
    returns the run, its progress bar and the frame to stop before."""
    out, config, resume, end = req.out_dir, req.config, req.resume, req.end
    cleanup.enter_context(output_lock(out, "nid slam"))
    if resume is None:
        clear_earlier_run(out, req.overwrite)
    seq = SlamSequence.open(reader, req.frames_path)
    ckpt = None
    if resume is not None:
        ckpt = resumable_checkpoint(resume, seq.fingerprint, seq.path, config)
        check_run_folder(out, resume, ckpt, seq)
    stop = cleanup.enter_context(_StopRequest(out / CKPT_FILENAME))
    bar: Progress | None = None

    def first_map_progress(done: int, total: int) -> None:
        if bar is not None:
            bar.set_postfix_str(f"building the map {done}/{total}")

    system, T_out_world = _start_system(
        seq, config, threads, ckpt, stop, first_map_progress, cleanup
    )
    del ckpt  # the state now lives in the system
    start = system.next_frame if resume is not None else 0
    check_end(end, start, resume)
    last = len(reader) if end is None else min(len(reader), end)
    bar = cleanup.enter_context(Progress(last - start, "slam", "frame", enabled=req.progress))
    if system.maps_in_background and not system.has_map:
        bar.set_postfix_str("starting the mapping process")
    run = _SlamRun(req, seq, system, stop, start, T_out_world, cleanup, t_start)
    return run, bar, last


def run_slam(
    frames_path: Path,
    out_dir: Path,
    config: Config,
    *,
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
    """Run tracking and mapping over a frames artifact: :func:`run_request` of the
    :class:`~nidtools.slam.run.plan.SlamRequest` these make (its fields say what each
    does)."""
    req = SlamRequest(
        Path(frames_path), Path(out_dir), config, resume, deterministic, progress,
        overwrite, end, save_inpainted, save_masks, tuple(observers), frame_choice,
    )  # fmt: skip
    return run_request(req)


def run_request(req: SlamRequest) -> SlamSummary:
    """Run one ``nid slam`` call.

    Raises:
        ArtifactError: unreadable or foreign frames file or checkpoint, a checkpoint
            of another sequence or config, an output folder that cannot be written.
    """
    t_start = time.perf_counter()
    req = dataclasses.replace(req, config=with_map_config(req.config))  # every map key stored
    threads = _configure_torch(req.config, req.deterministic)
    keep_freed_memory()
    with FramesReader(req.frames_path) as reader, contextlib.ExitStack() as cleanup:
        run, bar, last = _open_run(req, reader, threads, cleanup, t_start)
        outputs = FrameOutputs(req, run.seq.camera, cleanup)
        outputs.start(run.seq.camera, run.frame_out.T_out_world)
        run.system.inpaint_every_frame = outputs.shows_inpainted
        if req.frame_choice is not None:
            run.clock = req.frame_choice
        try:
            stopped_after = run.frames(last, bar, outputs)
            # The last checkpoint asks the mapping process for its map: it can fail
            # there too (out of memory for the state it sends, once every frame is in).
            return run.close(stopped_after, outputs)
        except MappingError as exc:
            bar.close()
            raise run.mapping_failed(exc) from None
