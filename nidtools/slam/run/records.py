"""What a slam run reports: ``log.jsonl`` (one record per frame, a ``run`` record per
call), the counts behind the summary, and the summary itself."""

from __future__ import annotations

import json
import logging
import resource
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nidtools.artifacts.slam_log import LOG_FILENAME, drop_frames_from
from nidtools.slam.run.outputs import (
    CKPT_FILENAME,
    TRAJ_FILENAME,
)
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking.frame_result import FrameResult

log = logging.getLogger(__name__)


DROPPED = "dropped: delivered while tracking was busy (slam.pace: realtime)"
"""The ``skipped`` reason of a frame the realtime pace dropped."""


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
    def skip_counts(self) -> str:
        """``reason: count, ...`` of the skipped frames ("none" without any)."""
        return ", ".join(f"{k}: {v}" for k, v in self.skipped_reasons.items()) or "none"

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
            out.append(f"skipped {self.skipped} frames ({self.skip_counts}); see {LOG_FILENAME}")
        written = self.written or [self.out_dir / n for n in (TRAJ_FILENAME, CKPT_FILENAME)]
        out.append("wrote " + ", ".join(str(p) for p in written))
        return out


class FrameLog:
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
class RunStats:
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
