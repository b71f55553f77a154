"""What happened to one frame in the slam loop: :class:`FrameResult`, the record that
``log.jsonl``, the summary and the per-frame outputs (masks, inpainted frames, a
recording) are made from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nidtools.slam.mapping.inpaint import InpaintResult
from nidtools.slam.mapping.map_server import Reply, RoundResult


@dataclass
class FrameResult:
    """What happened to one frame."""

    frame: int
    timestamp_s: float
    T_world_cam: np.ndarray | None
    """None when the frame was skipped."""
    skipped: str = ""
    keyframe: bool = False
    dynamic_share: float = 0.0
    """Share of the frame treated as dynamic (segmenter and motion masks together)."""
    motion_share: float = 0.0
    """Share of the frame that only the motion masks found (not the segmenter)."""
    mask: np.ndarray | None = field(default=None, repr=False)
    """(H, W) bool: the final dynamic mask, when it has any pixel."""
    segmenter_mask: np.ndarray | None = field(default=None, repr=False)
    """(H, W) bool: the segmenter's part of it (as the run used it), when it has any pixel."""
    overlap: float = float("nan")
    inpainted: InpaintResult | None = None
    selection: str = ""
    map_dropped: bool = False
    """``slam.pace: realtime``: the frame's mapping round was dropped (mapping was busy)."""
    map_depth_l1_m: float = float("nan")
    map_color_l1: float = float("nan")
    map_skipped_steps: int = 0
    track_loss: float | None = None
    lost: str = ""
    """Why the first estimate was not trusted (``nidtools.slam.tracking.lost``), or empty."""
    recovered: str = ""
    """For a lost frame: the hypothesis that held (e.g. ``keyframe 3 from features``);
    empty if none did (the frame then keeps the motion model's guess and is kept out of
    the keyframes and the map)."""
    seconds: dict[str, float] = field(default_factory=dict)
    map_reply: Reply[RoundResult] | None = field(default=None, repr=False)
    """The frame's mapping round, which may still run beside tracking (see :meth:`finish`)."""

    @property
    def finished(self) -> bool:
        """True once the frame's mapping round (if any) has run."""
        return self.map_reply is None or self.map_reply.done

    def finish(self) -> FrameResult:
        """Wait for the frame's mapping round and take its figures (re-raises its error)."""
        if self.map_reply is not None:
            done: RoundResult = self.map_reply.result()
            self.map_reply = None
            self.map_depth_l1_m = done.stats.depth_l1_m
            self.map_color_l1 = done.stats.color_l1
            self.map_skipped_steps = done.stats.skipped_steps
            self.seconds["map"] = done.seconds
        return self

    def log_record(self) -> dict:
        rec = {
            "frame": self.frame,
            "timestamp": self.timestamp_s,
            "skipped": self.skipped or None,
            "keyframe": self.keyframe,
            "dynamic_share": round(self.dynamic_share, 4),
            "motion_share": round(self.motion_share, 4),
            "overlap": None if np.isnan(self.overlap) else round(self.overlap, 4),
            "inpaint_masked": None if self.inpainted is None else self.inpainted.masked,
            "inpaint_filled_share": (
                None if self.inpainted is None else round(self.inpainted.filled_share, 4)
            ),
            "selection": self.selection or None,
            **({"map_dropped": True} if self.map_dropped else {}),
            "map_depth_l1_m": None
            if np.isnan(self.map_depth_l1_m)
            else round(self.map_depth_l1_m, 5),
            "map_color_l1": None if np.isnan(self.map_color_l1) else round(self.map_color_l1, 5),
            "map_skipped_steps": self.map_skipped_steps,
            "track_loss": self.track_loss,
            "lost": self.lost or None,
            "recovered": self.recovered or None,
        }
        rec.update({f"t_{k}_s": round(v, 4) for k, v in self.seconds.items()})
        return rec
