"""The SLAM state machine: one frame in, one pose out; tracking, keyframes, mapping.

The loop per frame (paper, Algorithm 1, with our tracking):

1. drop the frame's dynamic pixels (the refined mask) and invalid depth, and the
   movers the motion masks find from the predicted pose (:mod:`nidtools.slam.motion`);
2. track it: dense alignment to its reference keyframe (the last one), optional
   neural refinement against the map; motion masks again from the tracked pose, and
   the frame tracked again without what they add;
3. insert it as a keyframe when its dynamic share plus its overlap with the reference
   is low (or too long passed); a new keyframe is also aligned to older keyframes that
   overlap it, and all keyframe poses are solved as a pose graph
   (:mod:`nidtools.slam.posegraph`);
4. inpaint the frame's dynamic regions from the keyframes (after 3, so a new keyframe
   is stored unrepaired, with only what it measured);
5. every ``mapping.every`` frames, send a mapping round (the current frame and
   keyframes overlapping it, at their current poses) to the map, which may run in a
   process of its own (:mod:`nidtools.slam.map_server`): tracking does not wait for it;
   the map refines keyframe poses only with ``mapping.refine_poses`` (off by default).

A frame's pose is stored relative to its reference keyframe, so when the graph
moves keyframes, the frames tracked against them follow; :meth:`poses` gives the
current estimate of all of them, which is what ``traj.txt`` ends up holding.
Everything the loop depends on is in :meth:`SlamSystem.state`, so a resumed run
continues exactly where the checkpoint was taken.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.errors import ConfigError
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.checkpoint import SystemState, TrackerState
from nidtools.slam.inpaint import InpaintResult, inpaint
from nidtools.slam.keyframes import (
    Keyframe,
    backproject,
    coverage_voxels,
    needs_keyframe,
    overlap_share,
    round_kind,
    select_by_coverage,
    select_by_overlap,
)
from nidtools.slam.map_server import LocalMap, RemoteMap, Reply, RoundRequest, RoundResult
from nidtools.slam.motion import motion_mask, warp_slack_px
from nidtools.slam.odometry import Level, align
from nidtools.slam.posegraph import Edge, information_from_hessian, optimize
from nidtools.slam.tracker import Tracker

MIN_VALID_SHARE = 0.01
"""Frames with less valid (static) depth than this are skipped."""
PYRAMID_CACHE = 6
"""Keyframe pyramids kept for re-use (about 4 MB each at 640x480)."""
OVERLAP_POINTS = 400
"""Points of a view that overlap tests project (a regular subsample)."""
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
    """Share of the frame treated as dynamic (segmenter and motion masks together)."""
    motion_share: float = 0.0
    """Share of the frame that only the motion masks found (not the segmenter)."""
    mask: np.ndarray | None = field(default=None, repr=False)
    """(H, W) bool: the final dynamic mask, when it has any pixel."""
    overlap: float = float("nan")
    inpainted: InpaintResult | None = None
    selection: str = ""
    map_depth_l1_m: float = float("nan")
    map_color_l1: float = float("nan")
    map_skipped_steps: int = 0
    track_loss: float | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    map_reply: Reply | None = field(default=None, repr=False)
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
            "map_depth_l1_m": None
            if np.isnan(self.map_depth_l1_m)
            else round(self.map_depth_l1_m, 5),
            "map_color_l1": None if np.isnan(self.map_color_l1) else round(self.map_color_l1, 5),
            "map_skipped_steps": self.map_skipped_steps,
            "track_loss": self.track_loss,
        }
        rec.update({f"t_{k}_s": round(v, 4) for k, v in self.seconds.items()})
        return rec


class SlamSystem:
    """Tracking and mapping over a stream of :class:`PreprocessedFrame`."""

    def __init__(
        self,
        camera: PinholeCamera,
        cfg: SlamConfig,
        mapping_process: bool = False,
        mapping_threads: int = 1,
    ):
        """
        Args:
            mapping_process: map in a process of its own beside tracking (see
                :mod:`nidtools.slam.map_server`); ignored when the map feeds back into
                tracking (neural tracking steps, keyframe poses refined by the map),
                which needs each round finished before the next frame.
            mapping_threads: torch threads of that process.
        """
        if not cfg.tracking.prealign and cfg.tracking.neural_iters <= 0:
            raise ConfigError(
                "slam.tracking.prealign=false tracks by the neural steps alone: "
                "set slam.tracking.neural_iters > 0 too"
            )
        self.camera = camera
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        """Tracking and keyframe selection for mapping (this process)."""
        self.generator = torch.Generator().manual_seed(cfg.seed)
        feedback = cfg.tracking.neural_iters > 0 or cfg.mapping.refine_poses
        self.map: LocalMap | RemoteMap = (
            RemoteMap(camera, cfg, mapping_threads)
            if mapping_process and not feedback
            else LocalMap(camera, cfg)
        )
        self.has_map = False
        self._grow: tuple[np.ndarray, np.ndarray] | None = None
        """Box that new keyframes saw past the map, for the next round to grow it to."""
        self.tracker = Tracker(camera, cfg.tracking, cfg.render)
        self.keyframes: list[Keyframe] = []
        self.frame_refs: dict[int, tuple[int, np.ndarray]] = {}
        """Per tracked frame: its reference keyframe and ``T_kf_frame``; its pose is
        the keyframe's (refined) pose times that, see :meth:`pose`."""
        self.edges: list[Edge] = []
        """Pose-graph constraints between keyframes."""
        self._pyramids: OrderedDict[int, list[Level]] = OrderedDict()
        self._last_tracked: int | None = None
        self.map_progress: Callable[[int, int], None] | None = None
        """Called with (iterations done, total) while the first round builds the map."""
        self.view_depths: dict[int, np.ndarray] = {}
        self.last_keyframe_frame = -1
        self.next_frame = 0
        self.map_rounds = 0
        self.finalized = False
        """Whether the after-the-last-frame mapping pass has run."""

    # --------------------------------------------------------------- poses
    def pose(self, frame_index: int) -> np.ndarray:
        """(4, 4) current estimate of a tracked frame's ``T_world_cam``."""
        k, T_kf_frame = self.frame_refs[frame_index]
        return self.keyframes[k].T_world_cam @ T_kf_frame

    @property
    def poses(self) -> dict[int, np.ndarray]:
        """Frame index -> current ``T_world_cam`` of every tracked frame, in order."""
        return {i: self.pose(i) for i in sorted(self.frame_refs)}

    # --------------------------------------------------------------- helpers
    def _keyframe_pyramid(self, k: int) -> list[Level]:
        """The tracking pyramid of keyframe ``k`` (cached, least recently used out)."""
        if k in self._pyramids:
            self._pyramids.move_to_end(k)
            return self._pyramids[k]
        kf = self.keyframes[k]
        pyr = self.tracker.pyramid(kf.color_rgb, kf.depth_m, kf.dynamic)
        self._pyramids[k] = pyr
        while len(self._pyramids) > PYRAMID_CACHE:
            self._pyramids.popitem(last=False)
        return pyr

    def _view_sample(self, depth: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
        """(<= OVERLAP_POINTS, 3) world points of a view, for overlap tests."""
        pts = backproject(depth, self.camera, T_world_cam, step=16)
        return pts[:: max(1, len(pts) // OVERLAP_POINTS)]

    def _choose_reference(self, depth: np.ndarray) -> None:
        """Make the oldest keyframe that sees (nearly) as much of the predicted view as
        the best one the tracking reference (``tracking.reference: oldest``)."""
        pts = self._view_sample(depth, self.tracker.predict())
        shares = np.array([overlap_share(pts, kf, self.camera) for kf in self.keyframes])
        if shares.max() <= 0:
            return
        pick = int(np.flatnonzero(shares >= self.cfg.tracking.reference_ratio * shares.max())[0])
        if pick != self.tracker.ref_keyframe:
            self.tracker.set_reference(pick, self._keyframe_pyramid(pick))

    def _connect_keyframe(self, new: int, ref: int, T_ref_new: np.ndarray, hessian) -> None:
        """Pose-graph step for a new keyframe: its tracking edge, edges to older
        keyframes that overlap it (dense alignment), then Gauss-Newton on all poses."""
        gc = self.cfg.graph
        if hessian is not None:
            self.edges.append(
                Edge(ref, new, T_ref_new, information_from_hessian(hessian, T_ref_new))
            )
        kf = self.keyframes[new]
        pts = self._view_sample(kf.depth_m, kf.T_world_cam)
        shares = [
            (overlap_share(pts, self.keyframes[j], self.camera), j) for j in range(new) if j != ref
        ]
        candidates = sorted((s for s in shares if s[0] >= gc.min_overlap), reverse=True)
        pyr_new = self._keyframe_pyramid(new)
        added = 0
        for _, j in candidates[: gc.edges]:
            T_j_new = invert_pose(self.keyframes[j].T_world_cam) @ kf.T_world_cam
            res = align(self._keyframe_pyramid(j), pyr_new, T_j_new, self.tracker.align_cfg)
            if res.hessian is None or res.inlier_share < gc.min_inlier_share:
                continue
            d = invert_pose(T_j_new) @ res.T_ref_cur
            angle = rotation_angle_deg(d[None, :3, :3])[0]
            if np.linalg.norm(d[:3, 3]) > gc.max_correction_m or angle > gc.max_correction_deg:
                continue
            self.edges.append(
                Edge(j, new, res.T_ref_cur, information_from_hessian(res.hessian, res.T_ref_cur))
            )
            added += 1
        if added == 0:
            return  # a chain: the graph's optimum is where tracking put it
        poses = {k: kf.T_world_cam for k, kf in enumerate(self.keyframes)}
        for k, T in optimize(poses, self.edges, {0}, gc.iterations).items():
            self.keyframes[k].T_world_cam = T

    def dynamic_mask(self, frame: PreprocessedFrame) -> np.ndarray:
        """(H, W) bool: the pixels this run treats as dynamic (none with use_masks off)."""
        if not self.cfg.use_masks or frame.mask is None:
            return np.zeros(frame.depth_m.shape, dtype=bool)
        return frame.mask

    @staticmethod
    def measured_depth(frame: PreprocessedFrame) -> np.ndarray:
        """Revised depth, every pixel, with non-finite and negative values set to 0."""
        depth = np.nan_to_num(frame.depth_m, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
        depth[depth < 0] = 0
        return depth

    def static_depth(self, frame: PreprocessedFrame) -> np.ndarray:
        """Revised depth with dynamic and non-finite pixels set to 0 (= not used)."""
        return np.where(self.dynamic_mask(frame), np.float32(0), self.measured_depth(frame))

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
        mask: np.ndarray,
    ) -> None:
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
        k = len(self.keyframes) - 1
        self._pyramids[k] = pyramid
        self.tracker.set_reference(k, pyramid)
        self.map.call("add_keyframe", k, kf.color_rgb, kf.depth_m)
        if self.cfg.map.bounds is None and self.has_map:
            lo, hi = self._bounds_of(pts)
            if self._grow is not None:
                lo, hi = np.minimum(lo, self._grow[0]), np.maximum(hi, self._grow[1])
            self._grow = (lo, hi)  # applied by the next mapping round, in its thread

    def _round_request(
        self, color: np.ndarray, depth: np.ndarray, T: np.ndarray, is_keyframe: bool, first: bool
    ) -> tuple[RoundRequest, str]:
        """A mapping round's request: its keyframes (coverage or overlap selection) with
        their poses as they are now, and the current frame unless it is a keyframe."""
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
        grow, self._grow = self._grow, None
        req = RoundRequest(
            keyframes=[(i, self.keyframes[i].T_world_cam.copy(), i > 0) for i in chosen],
            # The current frame (inpainted) with its pose held fixed.
            current=None if is_keyframe else (color, depth, T.copy()),
            iterations=cfg.first_iters if first else cfg.iters,
            first=first,
            grow=grow,
        )
        return req, kind

    def _apply_pose_updates(self, done: RoundResult) -> None:
        """Keyframe poses the round refined (``mapping.refine_poses``: no mapping process)."""
        for k, T_new in zip(done.refined, done.stats.pose_updates, strict=False):
            if np.all(np.isfinite(T_new)):
                self.keyframes[k].T_world_cam = T_new

    def _motion_views(self, ref_index: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """(static depth, pose) of the keyframes that predict the frame for motion masks."""
        first = max(ref_index - self.cfg.motion.keyframes + 1, 0)
        return [(kf.depth_m, kf.T_world_cam) for kf in self.keyframes[first : ref_index + 1]]

    @property
    def _motion_on(self) -> bool:
        """Motion masks run unless off, or masking is off altogether (the static baseline)."""
        return self.cfg.motion.enabled and self.cfg.use_masks

    def _warp_slack(self) -> float:
        """Pixels a warp into the frame may be off, from the camera's rotation between
        the last two tracked frames (:func:`nidtools.slam.motion.warp_slack_px`); not
        from the frame's own estimate, whose error would widen its own tolerance."""
        return warp_slack_px(self.tracker.velocity, self.camera, self.cfg.motion)

    def _motion_and_retrack(self, frame, track, segmenter, depth, measured, views, slack, neural):
        """Add the motion mask (:mod:`nidtools.slam.motion`) to the segmenter's and track
        the frame again without it, while that adds pixels (``slam.motion``).

        ``depth``: the static depth under the segmenter's mask alone; ``measured``: the
        frame's depth, all pixels; ``views``: :meth:`_motion_views`; ``slack``:
        :meth:`_warp_slack`.
        Returns (track, union mask, static depth, the motion-only mask).
        """
        mc = self.cfg.motion
        mask = segmenter
        motion = np.zeros_like(mask)
        ref = self.keyframes[self.tracker.ref_keyframe]
        for attempt in range(mc.max_retracks + 1):
            found = motion_mask(measured, track.T_world_cam, views, self.camera, mc, slack)
            found &= ~segmenter
            added = np.count_nonzero(found & ~motion)
            motion |= found
            if added < mc.retrack_share * mask.size or attempt == mc.max_retracks:
                break
            mask = segmenter | motion
            depth = np.where(mask, np.float32(0), depth)
            pyramid = self.tracker.pyramid(frame.color_rgb, depth, mask)
            track = self.tracker.track(
                pyramid, ref.T_world_cam, neural, frame.color_rgb, depth, self.generator, self.rng
            )
        if motion.any():
            mask = segmenter | motion
            depth = np.where(mask, np.float32(0), depth)
        return track, mask, depth, motion

    # --------------------------------------------------------------- the loop
    def process(self, frame: PreprocessedFrame) -> FrameResult:
        """Track (and map) one frame; frames must come in order."""
        t0 = time.perf_counter()
        self.next_frame = frame.index + 1
        measured = self.measured_depth(frame)
        mask = self.dynamic_mask(frame)
        depth = np.where(mask, np.float32(0), measured)  # what static_depth gives
        segmenter_mask, segmenter_depth = mask, depth
        dynamic_share = float(mask.mean())
        result = FrameResult(frame.index, frame.timestamp_s, None, dynamic_share=dynamic_share)
        if np.count_nonzero(depth) < MIN_VALID_SHARE * depth.size:
            result.skipped = "no valid static depth"
            return result
        pyramid = self.tracker.pyramid(frame.color_rgb, depth, mask)
        first = not self.has_map
        if first:
            # The map's world is the ground truth's when the first frame has it.
            T = frame.T_world_cam.copy() if frame.T_world_cam is not None else np.eye(4)
            if self.cfg.map.bounds is not None:
                b = np.asarray(self.cfg.map.bounds, dtype=np.float64)
                lo, hi = b[:3], b[3:]
            else:
                lo, hi = self._bounds_of(backproject(depth, self.camera, T, step=8))
            self.map.call("create", lo, hi)
            self.has_map = True
            self._add_keyframe(frame, depth, T, pyramid, dynamic_share, mask)
            result.keyframe = True
            result.seconds["track"] = time.perf_counter() - t0
            self.frame_refs[frame.index] = (0, np.eye(4))
        else:
            if self.cfg.tracking.reference == "oldest":
                self._choose_reference(depth)
            ref_index = self.tracker.ref_keyframe
            ref = self.keyframes[ref_index]
            neural = None
            if self.cfg.tracking.neural_iters > 0:
                assert isinstance(self.map, LocalMap)  # map feedback keeps mapping here
                neural = self.map.server.nmap
            if self._motion_on:
                # Movers the segmenter missed, seen from the predicted pose, are kept out
                # of the first alignment already: they would pull it off.
                t1 = time.perf_counter()
                views = self._motion_views(ref_index)
                predicted = self.tracker.predict()
                slack = self._warp_slack()
                pre = motion_mask(measured, predicted, views, self.camera, self.cfg.motion, slack)
                pre &= ~mask
                if pre.any():
                    mask = mask | pre
                    depth = np.where(pre, np.float32(0), depth)
                    pyramid = self.tracker.pyramid(frame.color_rgb, depth, mask)
                result.seconds["motion"] = time.perf_counter() - t1
            track = self.tracker.track(
                pyramid, ref.T_world_cam, neural, frame.color_rgb, depth, self.generator, self.rng
            )
            kf_pyramid: list[Level] | None = pyramid
            if self._motion_on:
                t1 = time.perf_counter()
                track, mask, depth, motion = self._motion_and_retrack(
                    frame, track, segmenter_mask, segmenter_depth, measured, views, slack, neural
                )
                if motion.any():
                    # Only a keyframe keeps its pyramid: build it then, from the final mask.
                    kf_pyramid = None
                result.motion_share = float(motion.mean())
                dynamic_share = float(mask.mean())
                result.dynamic_share = dynamic_share
                result.seconds["motion"] += time.perf_counter() - t1
            T = track.T_world_cam
            result.overlap = track.overlap
            result.track_loss = track.neural_loss
            result.seconds["track"] = time.perf_counter() - t0 - result.seconds.get("motion", 0.0)
            if needs_keyframe(
                dynamic_share,
                track.overlap,
                frame.index - self.last_keyframe_frame,
                self.cfg.keyframes,
            ):
                if kf_pyramid is None:
                    kf_pyramid = self.tracker.pyramid(frame.color_rgb, depth, mask)
                self._add_keyframe(frame, depth, T, kf_pyramid, dynamic_share, mask)
                result.keyframe = True
                new = len(self.keyframes) - 1
                self.frame_refs[frame.index] = (new, np.eye(4))
                if self.cfg.graph.enabled:
                    t1 = time.perf_counter()
                    self._connect_keyframe(new, ref_index, track.T_ref_cur, track.hessian)
                    T = self.keyframes[new].T_world_cam
                    if self._last_tracked is not None:  # the motion model in the new frame
                        self.tracker.prev = self.pose(self._last_tracked)
                    result.seconds["graph"] = time.perf_counter() - t1
            else:
                self.frame_refs[frame.index] = (ref_index, track.T_ref_cur)
        self.tracker.accept(T)
        self._last_tracked = frame.index
        self.view_depths[frame.index] = depth[::VIEW_DEPTH_STRIDE, ::VIEW_DEPTH_STRIDE].astype(
            np.float16
        )
        result.T_world_cam = T
        result.mask = mask if mask.any() else None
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
            req, result.selection = self._round_request(color, map_depth, T, result.keyframe, first)
            # The first round builds the map from nothing: waited for, with progress.
            reply = self.map.call("round", req, progress=self.map_progress if first else None)
            if first:
                reply.result()
            if self.cfg.mapping.refine_poses:  # LocalMap: done already
                self._apply_pose_updates(reply.result())
            result.map_reply = reply
        return result

    def finish_map(self) -> Reply | None:
        """After the last frame: ``mapping.final_iters`` steps on all keyframes at once
        (once per run, however often it is resumed)."""
        iters = self.cfg.mapping.final_iters
        if self.finalized or iters <= 0 or not self.keyframes:
            return None
        self.finalized = True
        grow, self._grow = self._grow, None
        req = RoundRequest(
            keyframes=[(k, kf.T_world_cam.copy(), False) for k, kf in enumerate(self.keyframes)],
            current=None,
            iterations=iters,
            grow=grow,
        )
        return self.map.call("round", req)

    def close(self) -> None:
        """Stop the mapping process (if any) after what it was sent."""
        self.map.close()

    # --------------------------------------------------------------- state
    def state(self) -> SystemState:
        """Everything needed to continue exactly: map, optimiser, keyframes, poses, RNGs
        (arrays shared with the live system; :func:`~nidtools.slam.checkpoint.encode_state`
        copies them). Waits for the mapping rounds still running."""
        if self._grow is not None:  # the map a checkpoint holds covers every keyframe
            self.map.call("grow", *self._grow)
            self._grow = None
        return SystemState(
            map=self.map.call("state").result(),
            keyframes=list(self.keyframes),
            poses=self.poses,
            frame_refs=dict(self.frame_refs),
            edges=list(self.edges),
            last_tracked=self._last_tracked,
            view_depths=dict(self.view_depths),
            view_depth_stride=VIEW_DEPTH_STRIDE,
            tracker=TrackerState(
                self.tracker.ref_keyframe, self.tracker.prev, self.tracker.velocity
            ),
            last_keyframe_frame=self.last_keyframe_frame,
            next_frame=self.next_frame,
            map_rounds=self.map_rounds,
            finalized=self.finalized,
            rng=dict(self.rng.bit_generator.state),
            torch_generator=self.generator.get_state(),
        )

    def restore(self, state: SystemState) -> None:
        """Continue from a :meth:`state` (of a system with the same camera and config).

        The keyframes and arrays are taken over, not copied: pass a state decoded from
        a checkpoint, or one no other system goes on using."""
        self.map.call("load", state.map)
        self.has_map = state.map["map"] is not None
        self.keyframes = []
        for kf in state.keyframes:
            self.map.call("add_keyframe", len(self.keyframes), kf.color_rgb, kf.depth_m)
            self.keyframes.append(kf)
        self.frame_refs = dict(state.frame_refs)
        self.edges = list(state.edges)
        self._last_tracked = state.last_tracked
        self._pyramids.clear()
        self.view_depths = dict(state.view_depths)
        self.tracker.prev = state.tracker.prev
        self.tracker.velocity = state.tracker.velocity
        if self.keyframes:
            k = state.tracker.ref_keyframe
            self.tracker.set_reference(k, self._keyframe_pyramid(k))
        self.last_keyframe_frame = state.last_keyframe_frame
        self.next_frame = state.next_frame
        self.map_rounds = state.map_rounds
        self.finalized = state.finalized
        self.rng.bit_generator.state = state.rng
        self.generator.set_state(state.torch_generator)
