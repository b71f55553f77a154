"""The SLAM state machine: one frame in, one pose out; tracking, keyframes, mapping.

The loop per frame (paper, Algorithm 1, with our tracking):

1. drop the frame's dynamic pixels (the refined mask) and invalid depth;
2. track it: dense pre-alignment to the last keyframe, optional neural refinement;
3. insert it as a keyframe when its overlap with the last one is low (or too long
   passed), growing the map's extent if it sees past it;
4. every ``mapping.every`` frames, a mapping round on the current frame and
   keyframes overlapping it, refining those keyframes' poses.

Dynamic-scene parts (inpainting, mask-guided keyframes) slot in at 1 and 3.
Everything the loop depends on is in :meth:`state_dict`, so a resumed run
continues exactly where the checkpoint was taken.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.slam.inpaint import InpaintResult, inpaint
from nidtools.slam.keyframes import (
    Keyframe,
    backproject,
    coverage_voxels,
    needs_keyframe,
    round_kind,
    select_by_coverage,
    select_by_overlap,
)
from nidtools.slam.mapper import Mapper, MapSource
from nidtools.slam.neural_map import MapSpec, NeuralMap
from nidtools.slam.tracker import Tracker

MIN_VALID_SHARE = 0.01
"""Frames with less valid (static) depth than this are skipped."""
VIEW_DEPTH_STRIDE = 8
"""Every tracked frame keeps its depth subsampled by this much, for extract-mesh's
visibility culling (a 640x480 frame: 80x60 half floats, 9.6 kB)."""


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
    overlap: float = float("nan")
    inpainted: InpaintResult | None = None
    selection: str = ""
    map_depth_l1_m: float = float("nan")
    map_color_l1: float = float("nan")
    map_skipped_steps: int = 0
    track_loss: float | None = None
    seconds: dict[str, float] = field(default_factory=dict)

    def log_record(self) -> dict:
        rec = {
            "frame": self.frame,
            "timestamp": self.timestamp_s,
            "skipped": self.skipped or None,
            "keyframe": self.keyframe,
            "dynamic_share": round(self.dynamic_share, 4),
            "overlap": None if np.isnan(self.overlap) else round(self.overlap, 4),
            "inpaint_masked": None if self.inpainted is None else self.inpainted.masked,
            "inpaint_filled_share": (
                None if self.inpainted is None else round(self.inpainted.filled_share, 4)
            ),
            "selection": self.selection or None,
            "map_depth_l1_m": None
            if np.isnan(self.map_depth_l1_m)
            else round(self.map_depth_l1_m, 5),
            "map_color_l1": None if np.isnan(self.map_color_l1) else round(self.map_color_l1, 5),
            "map_skipped_steps": self.map_skipped_steps,
            "track_loss": self.track_loss,
        }
        rec.update({f"t_{k}_s": round(v, 4) for k, v in self.seconds.items()})
        return rec


def map_spec(cfg: SlamConfig) -> MapSpec:
    m = cfg.map
    return MapSpec(tuple(m.voxel_m), tuple(m.feature_dims), m.color_dim, m.hidden)


class SlamSystem:
    """Tracking and mapping over a stream of :class:`PreprocessedFrame`."""

    def __init__(self, camera: PinholeCamera, cfg: SlamConfig):
        self.camera = camera
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.tracker = Tracker(camera, cfg.tracking, cfg.render)
        self.nmap: NeuralMap | None = None
        self.mapper: Mapper | None = None
        self.keyframes: list[Keyframe] = []
        self.poses: dict[int, np.ndarray] = {}
        self.view_depths: dict[int, np.ndarray] = {}
        self.last_keyframe_frame = -1
        self.next_frame = 0
        self.map_rounds = 0

    # --------------------------------------------------------------- helpers
    def dynamic_mask(self, frame: PreprocessedFrame) -> np.ndarray:
        """(H, W) bool: the pixels this run treats as dynamic (none with use_masks off)."""
        if not self.cfg.use_masks or frame.mask is None:
            return np.zeros(frame.depth_m.shape, dtype=bool)
        return frame.mask

    def static_depth(self, frame: PreprocessedFrame) -> np.ndarray:
        """Revised depth with dynamic and non-finite pixels set to 0 (= not used)."""
        depth = np.nan_to_num(frame.depth_m, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
        depth[depth < 0] = 0
        return np.where(self.dynamic_mask(frame), np.float32(0), depth)

    def _bounds_of(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The box around world points (N, 3), robust to outliers, plus the margin."""
        lo, hi = np.percentile(pts, 0.5, axis=0), np.percentile(pts, 99.5, axis=0)
        margin = self.cfg.map.margin_m
        return lo - margin, hi + margin

    def _add_keyframe(
        self,
        frame: PreprocessedFrame,
        depth: np.ndarray,
        T: np.ndarray,
        pyramid,
        dynamic_share: float,
    ) -> None:
        mask = self.dynamic_mask(frame)
        kf = Keyframe(
            frame.index,
            frame.timestamp_s,
            frame.color_rgb,
            depth,
            T.copy(),
            dynamic_share,
            mask.copy() if mask.any() else None,
        )
        pts = backproject(depth, self.camera, T, step=8)
        kf.voxels = coverage_voxels(pts)
        self.keyframes.append(kf)
        self.last_keyframe_frame = frame.index
        self.tracker.set_reference(len(self.keyframes) - 1, pyramid)
        if self.cfg.map.bounds is None and self.nmap is not None:
            lo, hi = self._bounds_of(pts)
            if self.nmap.grow_to(lo, hi):
                self.mapper.rebuild_optimizer()

    def _map_round(
        self, color: np.ndarray, depth: np.ndarray, T: np.ndarray, is_keyframe: bool, first: bool
    ) -> tuple[float, float, int, str]:
        """One mapping round; returns (depth L1, colour L1, skipped steps, selection kind)."""
        cfg = self.cfg.mapping
        kind = round_kind(self.map_rounds, cfg.selection, cfg.coverage_period)
        self.map_rounds += 1
        if kind == "coverage":
            chosen = select_by_coverage(self.keyframes, cfg.keyframes)
        else:
            current_points = backproject(depth, self.camera, T, step=16)
            chosen = select_by_overlap(
                current_points, self.keyframes, cfg.keyframes, self.camera, self.rng
            )
        sources, owners = [], []
        for i in chosen:
            kf = self.keyframes[i]
            sources.append(
                MapSource(kf.color_rgb, kf.depth_m, kf.valid_flat, kf.T_world_cam, refine=i > 0)
            )
            owners.append(i)
        if not is_keyframe:  # the current frame (inpainted), its pose held fixed
            sources.append(MapSource(color, depth, np.flatnonzero(depth.reshape(-1) > 0), T))
        iters = cfg.first_iters if first else cfg.iters
        stats = self.mapper.round(sources, iters, first, self.generator, self.rng)
        refined = [i for i, s in zip(owners, sources, strict=False) if s.refine]
        for i, T_new in zip(refined, stats.pose_updates, strict=False):  # none if not refining
            if np.all(np.isfinite(T_new)):
                self.keyframes[i].T_world_cam = T_new
        return stats.depth_l1_m, stats.color_l1, stats.skipped_steps, kind

    # --------------------------------------------------------------- the loop
    def process(self, frame: PreprocessedFrame) -> FrameResult:
        """Track (and map) one frame; frames must come in order."""
        t0 = time.perf_counter()
        self.next_frame = frame.index + 1
        depth = self.static_depth(frame)
        mask = self.dynamic_mask(frame)
        dynamic_share = float(mask.mean())
        result = FrameResult(frame.index, frame.timestamp_s, None, dynamic_share=dynamic_share)
        if np.count_nonzero(depth) < MIN_VALID_SHARE * depth.size:
            result.skipped = "no valid static depth"
            return result
        pyramid = self.tracker.pyramid(frame.color_rgb, depth, mask)
        first = self.nmap is None
        if first:
            # The map's world is the ground truth's when the first frame has it.
            T = frame.T_world_cam.copy() if frame.T_world_cam is not None else np.eye(4)
            if self.cfg.map.bounds is not None:
                b = np.asarray(self.cfg.map.bounds, dtype=np.float64)
                lo, hi = b[:3], b[3:]
            else:
                lo, hi = self._bounds_of(backproject(depth, self.camera, T, step=8))
            self.nmap = NeuralMap(lo, hi, map_spec(self.cfg), seed=self.cfg.seed)
            self.mapper = Mapper(self.nmap, self.camera, self.cfg.mapping, self.cfg.render)
            self._add_keyframe(frame, depth, T, pyramid, dynamic_share)
            result.keyframe = True
            result.seconds["track"] = time.perf_counter() - t0
        else:
            ref = self.keyframes[self.tracker.ref_keyframe]
            neural = self.nmap if self.cfg.tracking.neural_iters > 0 else None
            track = self.tracker.track(
                pyramid, ref.T_world_cam, neural, frame.color_rgb, depth, self.generator, self.rng
            )
            T = track.T_world_cam
            result.overlap = track.overlap
            result.track_loss = track.neural_loss
            result.seconds["track"] = time.perf_counter() - t0
            if needs_keyframe(
                dynamic_share,
                track.overlap,
                frame.index - self.last_keyframe_frame,
                self.cfg.keyframes,
            ):
                self._add_keyframe(frame, depth, T, pyramid, dynamic_share)
                result.keyframe = True
        self.tracker.accept(T)
        self.poses[frame.index] = T
        self.view_depths[frame.index] = depth[::VIEW_DEPTH_STRIDE, ::VIEW_DEPTH_STRIDE].astype(
            np.float16
        )
        result.T_world_cam = T
        color, map_depth = frame.color_rgb, depth
        ic = self.cfg.inpainting
        if ic.enabled and mask.any() and not first:
            t1 = time.perf_counter()
            result.inpainted = inpaint(
                frame.color_rgb,
                depth,
                mask,
                T,
                self.camera,
                self.keyframes,
                ic.max_keyframes,
                ic.occlusion_margin_m,
            )
            color, map_depth = result.inpainted.color_rgb, result.inpainted.depth_m
            result.seconds["inpaint"] = time.perf_counter() - t1
        if first or frame.index % max(self.cfg.mapping.every, 1) == 0:
            t1 = time.perf_counter()
            (
                result.map_depth_l1_m,
                result.map_color_l1,
                result.map_skipped_steps,
                result.selection,
            ) = self._map_round(color, map_depth, T, result.keyframe, first)
            result.seconds["map"] = time.perf_counter() - t1
        return result

    # --------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """Everything needed to continue exactly: map, optimiser, keyframes, poses, RNGs."""
        return {
            "map": None if self.nmap is None else self.nmap.state_dict(),
            "map_geometry": None if self.nmap is None else self.nmap.geometry(),
            "optimizer": None if self.mapper is None else self.mapper.optimizer.state_dict(),
            "keyframes": [
                {
                    "frame": k.frame,
                    "timestamp_s": k.timestamp_s,
                    "dynamic_share": k.dynamic_share,
                    "dynamic": None if k.dynamic is None else torch.from_numpy(k.dynamic.copy()),
                    "voxels": torch.from_numpy(k.voxels.copy()),
                    "color_rgb": torch.from_numpy(k.color_rgb.copy()),
                    "depth_m": torch.from_numpy(k.depth_m.copy()),
                    "T_world_cam": torch.from_numpy(k.T_world_cam.copy()),
                }
                for k in self.keyframes
            ],
            "poses": {i: torch.from_numpy(T.copy()) for i, T in self.poses.items()},
            "view_depths": {i: torch.from_numpy(d.copy()) for i, d in self.view_depths.items()},
            "view_depth_stride": VIEW_DEPTH_STRIDE,
            "tracker": {
                "ref_keyframe": self.tracker.ref_keyframe,
                "prev": None
                if self.tracker.prev is None
                else torch.from_numpy(self.tracker.prev.copy()),
                "velocity": torch.from_numpy(self.tracker.velocity.copy()),
            },
            "last_keyframe_frame": self.last_keyframe_frame,
            "next_frame": self.next_frame,
            "map_rounds": self.map_rounds,
            "rng": self.rng.bit_generator.state,
            "torch_generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        if state["map"] is not None:
            self.nmap = NeuralMap.from_geometry(map_spec(self.cfg), state["map_geometry"])
            self.nmap.load_state_dict(state["map"])
            self.mapper = Mapper(self.nmap, self.camera, self.cfg.mapping, self.cfg.render)
            self.mapper.optimizer.load_state_dict(state["optimizer"])
        self.keyframes = []
        for k in state["keyframes"]:
            kf = Keyframe(
                k["frame"],
                k["timestamp_s"],
                k["color_rgb"].numpy(),
                k["depth_m"].numpy(),
                k["T_world_cam"].numpy(),
                k["dynamic_share"],
                None if k["dynamic"] is None else k["dynamic"].numpy(),
            )
            kf.voxels = k["voxels"].numpy()
            self.keyframes.append(kf)
        self.poses = {int(i): T.numpy() for i, T in state["poses"].items()}
        self.view_depths = {int(i): d.numpy() for i, d in state["view_depths"].items()}
        tr = state["tracker"]
        self.tracker.prev = None if tr["prev"] is None else tr["prev"].numpy()
        self.tracker.velocity = tr["velocity"].numpy()
        if self.keyframes:
            ref = self.keyframes[tr["ref_keyframe"]]
            self.tracker.set_reference(
                tr["ref_keyframe"], self.tracker.pyramid(ref.color_rgb, ref.depth_m, ref.dynamic)
            )
        self.last_keyframe_frame = state["last_keyframe_frame"]
        self.next_frame = state["next_frame"]
        self.map_rounds = state["map_rounds"]
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["torch_generator"])
