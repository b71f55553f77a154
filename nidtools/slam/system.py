"""The SLAM state machine: one frame in, one pose out; tracking, keyframes, mapping.

The loop per frame (paper, Algorithm 1, with our tracking):

1. drop the frame's dynamic pixels (the refined mask) and invalid depth, and the
   movers the motion masks find from the predicted pose (:mod:`nidtools.slam.motion`);
2. track it against its reference keyframe (the last one) with the configured
   front-end (:mod:`nidtools.slam.frontends`: dense alignment, or features then dense),
   optional neural refinement against the map; motion masks again from the tracked
   pose, and the frame tracked again without what they add;
3. check the estimate (:mod:`nidtools.slam.lost`): a jump, too little static overlap
   or a disagreement with the features marks the frame lost, and it is tracked again
   from other hypotheses (the keyframes that overlap its predicted view most, from the
   motion guess and, with features, from PnP); if none holds, the frame keeps the
   motion model's guess and goes no further (no keyframe, no inpainting, no mapping);
4. insert it as a keyframe when its dynamic share plus its overlap with the reference
   is low, when its static overlap falls below a floor (a crowd), or when too long
   passed; a new keyframe is also aligned to older keyframes that overlap it, and all
   keyframe poses are solved as a pose graph (:mod:`nidtools.slam.posegraph`);
5. inpaint the frame's dynamic regions from the keyframes (after 4, so a new keyframe
   is stored unrepaired, with only what it measured);
6. every ``mapping.every`` frames, send a mapping round (the current frame and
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

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.errors import ConfigError
from nidtools.geometry import invert_pose, orthonormalize_pose, rotation_angle_deg
from nidtools.slam.checkpoint import SystemState, TrackerState
from nidtools.slam.frontends import FrameView, MotionModel, TrackResult, build_frontend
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
from nidtools.slam.lost import lost_reason
from nidtools.slam.map_server import (
    LocalMap,
    MappingError,
    RemoteMap,
    Reply,
    RoundRequest,
    RoundResult,
)
from nidtools.slam.maps import map_budget_bytes, map_class
from nidtools.slam.motion import motion_mask, warp_slack_px
from nidtools.slam.neural_tracking import refine_pose
from nidtools.slam.posegraph import Edge, information_from_hessian, optimize

log = logging.getLogger(__name__)

MIN_VALID_SHARE = 0.01
"""Frames with less valid (static) depth than this are skipped."""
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
    lost: str = ""
    """Why the first estimate was not trusted (``nidtools.slam.lost``), or empty."""
    recovered: str = ""
    """For a lost frame: the hypothesis that held (e.g. ``keyframe 3 from features``);
    empty if none did (the frame then keeps the motion model's guess and is kept out of
    the keyframes and the map)."""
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
            "lost": self.lost or None,
            "recovered": self.recovered or None,
        }
        rec.update({f"t_{k}_s": round(v, 4) for k, v in self.seconds.items()})
        return rec


@dataclass
class _FrameInputs:
    """A frame's depth and masks as tracking goes: the segmenter's part is fixed, the
    motion masks add to it."""

    measured: np.ndarray
    """(H, W) float32 revised depth, every pixel (non-finite and negative set to 0)."""
    segmenter: np.ndarray
    """(H, W) bool: the segmenter's dynamic mask (none with ``use_masks`` off)."""
    segmenter_depth: np.ndarray
    """``measured`` with the segmenter's pixels 0."""
    mask: np.ndarray
    """(H, W) bool: the mask in use (segmenter and motion masks)."""
    depth: np.ndarray
    """``measured`` with ``mask``'s pixels 0: what tracking and mapping use."""
    view: FrameView | None = None
    """The front-end's view of the frame under ``mask``."""


class SlamSystem:
    """Tracking and mapping over a stream of :class:`PreprocessedFrame`."""

    def __init__(
        self,
        camera: PinholeCamera,
        cfg: SlamConfig,
        mapping_process: bool = False,
        mapping_threads: int = 1,
        stop_requested: Callable[[], bool] | None = None,
    ):
        """
        Args:
            mapping_process: map in a process of its own beside tracking (see
                :mod:`nidtools.slam.map_server`); ignored when the map feeds back into
                tracking (neural tracking steps, keyframe poses refined by the map),
                which needs each round finished before the next frame.
            mapping_threads: torch threads of that process.
            stop_requested: whether the run was asked to stop (SIGINT, SIGTERM): waits
                for that process then end within seconds.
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
            RemoteMap(camera, cfg, mapping_threads, stop_requested=stop_requested)
            if mapping_process and not feedback
            else LocalMap(camera, cfg)
        )
        self.has_map = False
        self._grow: tuple[np.ndarray, np.ndarray] | None = None
        """Box that new keyframes saw past the map, for the next round to grow it to."""
        self._box: tuple[np.ndarray, np.ndarray] | None = None
        """The box the map covers (or will, once ``_grow`` is applied)."""
        self.budget_bytes = map_budget_bytes(cfg.map)
        self.growth_refused = 0
        """Keyframes whose view the map's budget kept it from growing to."""
        self.frontend = build_frontend(camera, cfg.tracking)
        self.motion = MotionModel()
        self.ref_keyframe = -1
        """The keyframe the next frame is tracked against."""
        self.keyframes: list[Keyframe] = []
        self.frame_refs: dict[int, tuple[int, np.ndarray]] = {}
        """Per tracked frame: its reference keyframe and ``T_kf_frame``; its pose is
        the keyframe's (refined) pose times that, see :meth:`pose`."""
        self.edges: list[Edge] = []
        """Pose-graph constraints between keyframes."""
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
    def _view_sample(self, depth: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
        """(<= OVERLAP_POINTS, 3) world points of a view, for overlap tests."""
        pts = backproject(depth, self.camera, T_world_cam, step=16)
        return pts[:: max(1, len(pts) // OVERLAP_POINTS)]

    def _overlaps(self, depth: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
        """(keyframes,) share of a view (at a pose) that each keyframe sees."""
        pts = self._view_sample(depth, T_world_cam)
        return np.array([overlap_share(pts, kf, self.camera) for kf in self.keyframes])

    def _choose_reference(self, depth: np.ndarray) -> None:
        """Make the oldest keyframe that sees (nearly) as much of the predicted view as
        the best one the tracking reference (``tracking.reference: oldest``)."""
        shares = self._overlaps(depth, self.motion.predict())
        if shares.max() <= 0:
            return
        self.ref_keyframe = int(
            np.flatnonzero(shares >= self.cfg.tracking.reference_ratio * shares.max())[0]
        )

    def _connect_keyframe(self, new: int, ref: int, T_ref_new: np.ndarray, hessian) -> None:
        """Pose-graph step for a new keyframe: its tracking edge, edges to older
        keyframes that overlap it (measured by the front-end), then Gauss-Newton on all
        poses."""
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
        added = 0
        for _, j in candidates[: gc.edges]:
            T_j_new = invert_pose(self.keyframes[j].T_world_cam) @ kf.T_world_cam
            edge = self.frontend.relative_pose(j, new, T_j_new)
            if edge is None or edge.inlier_share < gc.min_inlier_share:
                continue
            d = invert_pose(T_j_new) @ edge.T_a_b
            angle = rotation_angle_deg(d[None, :3, :3])[0]
            if np.linalg.norm(d[:3, 3]) > gc.max_correction_m or angle > gc.max_correction_deg:
                continue
            self.edges.append(
                Edge(j, new, edge.T_a_b, information_from_hessian(edge.hessian, edge.T_a_b))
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
        view: FrameView | None,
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
        self.frontend.add_keyframe(k, kf, view)
        self.ref_keyframe = k
        self.map.call("add_keyframe", k, kf.color_rgb, kf.depth_m)
        if self.cfg.map.bounds is None and self.has_map:
            box = self._grown_box(pts)
            if box is None:
                self.growth_refused += 1
                if self.growth_refused == 1:
                    log.warning(
                        "the map would grow past its budget of %.0f MB at frame %d "
                        "(slam.map.max_memory_mb): it keeps its extent, and what lies beyond "
                        "is not mapped",
                        self.budget_bytes / 1e6,
                        frame.index,
                    )
            else:
                self._box = self._grow = box  # applied by the next mapping round

    def _grown_box(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The map's box grown to cover world points (N, 3) (with the margin), or None if
        that would take the map past its budget."""
        assert self._box is not None
        lo, hi = self._bounds_of(pts)
        lo, hi = np.minimum(lo, self._box[0]), np.maximum(hi, self._box[1])
        if map_class(self.cfg.map.kind).memory_bytes(self.cfg.map, lo, hi) > self.budget_bytes:
            return None
        return lo, hi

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
        return warp_slack_px(self.motion.velocity, self.camera, self.cfg.motion)

    # --------------------------------------------------------------- tracking
    def _track(
        self, frame: PreprocessedFrame, inp: _FrameInputs, k: int, T_world_guess: np.ndarray
    ) -> TrackResult:
        """The frame (under ``inp.mask``) tracked against keyframe ``k`` from a guess: the
        front-end's estimate, then the neural steps against the map if configured."""
        assert inp.view is not None
        tc = self.cfg.tracking
        T_world_ref = self.keyframes[k].T_world_cam
        if tc.prealign:
            track = self.frontend.track(inp.view, k, T_world_ref, T_world_guess)
        else:  # NICE-SLAM / NID-SLAM: the neural steps start from the motion model
            track = TrackResult(T_world_guess, invert_pose(T_world_ref) @ T_world_guess, 0.0)
        if tc.neural_iters > 0:
            assert isinstance(self.map, LocalMap)  # map feedback keeps mapping here
            nmap = self.map.server.nmap
            assert nmap is not None
            T, track.neural_loss = refine_pose(
                nmap,
                track.T_world_cam,
                frame.color_rgb,
                inp.depth,
                self.camera,
                tc,
                self.cfg.render,
                self.generator,
                self.rng,
            )
            track.T_world_cam, track.hessian = T, None  # no longer what the alignment measured
            track.T_ref_cur = orthonormalize_pose(invert_pose(T_world_ref) @ T)
        if not tc.prealign:  # the keyframe rules need the overlap
            o = self.frontend.overlap(inp.view, k, track.T_ref_cur)
            track.overlap, track.support = o.share, o.support
        return track

    def _mask_out(self, frame: PreprocessedFrame, inp: _FrameInputs, mask: np.ndarray) -> None:
        """Use ``mask`` (a superset of the segmenter's) from now on, with a new view."""
        inp.mask = mask
        inp.depth = np.where(mask, np.float32(0), inp.segmenter_depth)
        inp.view = self.frontend.view(frame.color_rgb, inp.depth, mask, inp.view)

    def _motion_and_retrack(
        self, frame: PreprocessedFrame, inp: _FrameInputs, track: TrackResult, k: int, views, slack
    ) -> tuple[TrackResult, np.ndarray, bool]:
        """Add the motion mask (:mod:`nidtools.slam.motion`) to the segmenter's and track
        the frame again without it, while that adds pixels (``slam.motion``).

        ``views``: :meth:`_motion_views`; ``slack``: :meth:`_warp_slack`. Updates
        ``inp`` to the final mask; returns (track, the motion-only mask, whether
        ``inp.view`` is the view under the final mask).
        """
        mc = self.cfg.motion
        motion = np.zeros_like(inp.segmenter)
        for attempt in range(mc.max_retracks + 1):
            found = motion_mask(inp.measured, track.T_world_cam, views, self.camera, mc, slack)
            found &= ~inp.segmenter
            added = np.count_nonzero(found & ~motion)
            motion |= found
            if added < mc.retrack_share * motion.size or attempt == mc.max_retracks:
                break
            self._mask_out(frame, inp, inp.segmenter | motion)
            track = self._track(frame, inp, k, self.motion.predict())
        # The final mask is what the check at the tracked pose found (the prediction's
        # finds are dropped); the view is not rebuilt for it: only a keyframe needs it.
        current = not motion.any()
        inp.mask = inp.segmenter | motion
        inp.depth = np.where(inp.mask, np.float32(0), inp.segmenter_depth)
        return track, motion, current

    def _recover(
        self, frame: PreprocessedFrame, inp: _FrameInputs, failed: int
    ) -> tuple[TrackResult, int, str] | None:
        """Track a lost frame again from other hypotheses: the keyframes that overlap its
        predicted view most (``tracking.lost.hypotheses``), from the motion guess (and,
        with a feature front-end, from PnP), and keyframe ``failed`` from the last
        trusted pose (the camera stood still). The hypothesis that passes
        :func:`lost_reason` with the most overlap wins; None if none passes."""
        predicted = self.motion.predict()
        shares = self._overlaps(inp.depth, predicted)
        order = [int(j) for j in np.argsort(-shares, kind="stable") if shares[j] > 0]
        tries = [(j, predicted, "motion") for j in order if j != failed]
        tries = tries[: self.cfg.tracking.lost.hypotheses]
        assert self.motion.prev is not None
        tries.append((failed, self.motion.prev, "still"))
        best: tuple[TrackResult, int, str] | None = None
        for j, guess, name in tries:
            track = self._track(frame, inp, j, guess)
            if self._lost_reason(frame, inp, track):
                continue
            if best is None or track.overlap > best[0].overlap:
                how = track.start if track.start.startswith("features") else name
                best = (track, j, f"keyframe {j} from {how}")
        return best

    def _lost_reason(self, frame: PreprocessedFrame, inp: _FrameInputs, track: TrackResult) -> str:
        prev_t = self.motion.prev_timestamp_s
        dt = None if prev_t is None else frame.timestamp_s - prev_t
        why = lost_reason(track, self.motion.prev, dt, self.cfg.tracking)
        if not why and self._box is not None and self.cfg.map.bounds is None:
            # A view the map could not grow to (a runaway track) is not trusted either.
            if self._grown_box(self._view_sample(inp.depth, track.T_world_cam)) is None:
                why = f"outside the map's budget ({self.budget_bytes / 1e6:.0f} MB)"
        return why

    def _track_frame(
        self, frame: PreprocessedFrame, inp: _FrameInputs, result: FrameResult
    ) -> tuple[TrackResult, int, bool]:
        """Masks, tracking, motion masks and the lost check of a frame after the first.

        Returns (track, its reference keyframe, whether ``inp.view`` is the view under
        the final mask); ``result.lost`` says whether the track is to be trusted."""
        t0 = time.perf_counter()
        if self.cfg.tracking.reference == "oldest":
            self._choose_reference(inp.depth)
        k = self.ref_keyframe
        views, slack = [], 0.0
        if self._motion_on:
            # Movers the segmenter missed, seen from the predicted pose, are kept out
            # of the first alignment already: they would pull it off.
            views = self._motion_views(k)
            slack = self._warp_slack()
            pre = motion_mask(
                inp.measured, self.motion.predict(), views, self.camera, self.cfg.motion, slack
            )
            pre &= ~inp.mask
            if pre.any():
                inp.mask = inp.mask | pre
                inp.depth = np.where(pre, np.float32(0), inp.depth)
                inp.view = self.frontend.view(frame.color_rgb, inp.depth, inp.mask, inp.view)
            result.seconds["motion"] = time.perf_counter() - t0
        track = self._track(frame, inp, k, self.motion.predict())
        current = True
        if self._motion_on:
            t1 = time.perf_counter()
            track, motion, current = self._motion_and_retrack(frame, inp, track, k, views, slack)
            result.motion_share = float(motion.mean())
            result.seconds["motion"] += time.perf_counter() - t1
        result.lost = self._lost_reason(frame, inp, track)
        if result.lost:
            t1 = time.perf_counter()
            found = self._recover(frame, inp, k)
            if found is not None:
                track, k, result.recovered = found
            result.seconds["recover"] = time.perf_counter() - t1
        return track, k, current

    # --------------------------------------------------------------- the loop
    def process(self, frame: PreprocessedFrame) -> FrameResult:
        """Track (and map) one frame; frames must come in order."""
        t0 = time.perf_counter()
        self.next_frame = frame.index + 1
        measured = self.measured_depth(frame)
        mask = self.dynamic_mask(frame)
        depth = np.where(mask, np.float32(0), measured)  # what static_depth gives
        inp = _FrameInputs(measured, mask, depth, mask, depth)
        result = FrameResult(frame.index, frame.timestamp_s, None, dynamic_share=float(mask.mean()))
        if np.count_nonzero(depth) < MIN_VALID_SHARE * depth.size:
            result.skipped = "no valid static depth"
            return result
        inp.view = self.frontend.view(frame.color_rgb, depth, mask)
        first = not self.has_map
        trusted = True
        if first:
            T = self._start_map(frame, inp, result)
        else:
            track, k, current = self._track_frame(frame, inp, result)
            result.dynamic_share = float(inp.mask.mean())
            result.overlap = track.overlap
            result.track_loss = track.neural_loss
            result.seconds["track"] = time.perf_counter() - t0 - result.seconds.get("motion", 0.0)
            trusted = not result.lost or bool(result.recovered)
            if trusted:
                T = self._place(frame, inp, result, track, k, current)
            else:  # lost: the motion model's guess, kept out of keyframes and map
                T = self.motion.predict()
                self.frame_refs[frame.index] = (k, invert_pose(self.keyframes[k].T_world_cam) @ T)
        self.motion.accept(T, frame.timestamp_s)
        self._last_tracked = frame.index
        result.T_world_cam = T
        result.mask = inp.mask if inp.mask.any() else None
        if trusted:
            self.view_depths[frame.index] = inp.depth[
                ::VIEW_DEPTH_STRIDE, ::VIEW_DEPTH_STRIDE
            ].astype(np.float16)
            self._map_frame(frame, inp, result, T, first)
        return result

    def _start_map(self, frame: PreprocessedFrame, inp: _FrameInputs, result: FrameResult):
        """The first frame: the map's box, the first keyframe; returns its pose."""
        t0 = time.perf_counter()
        # The map's world is the ground truth's when the first frame has it.
        T = frame.T_world_cam.copy() if frame.T_world_cam is not None else np.eye(4)
        if self.cfg.map.bounds is not None:
            b = np.asarray(self.cfg.map.bounds, dtype=np.float64)
            lo, hi = b[:3], b[3:]
        else:
            lo, hi = self._bounds_of(backproject(inp.depth, self.camera, T, step=8))
        self.map.call("create", lo, hi)
        self.has_map = True
        self._box = (lo, hi)
        self._add_keyframe(frame, inp.depth, T, inp.view, result.dynamic_share, inp.mask)
        result.keyframe = True
        result.seconds["track"] = time.perf_counter() - t0
        self.frame_refs[frame.index] = (0, np.eye(4))
        return T

    def _place(
        self,
        frame: PreprocessedFrame,
        inp: _FrameInputs,
        result: FrameResult,
        track: TrackResult,
        k: int,
        current: bool,
    ) -> np.ndarray:
        """A trusted track: a new keyframe (and pose-graph step) or a frame relative to
        its reference; returns its pose."""
        T = track.T_world_cam
        kc = self.cfg.keyframes
        if not needs_keyframe(
            result.dynamic_share, track.overlap, frame.index - self.last_keyframe_frame, kc
        ):
            self.ref_keyframe = k
            self.frame_refs[frame.index] = (k, track.T_ref_cur)
            return T
        view = inp.view if current else None  # else made from the keyframe when needed
        self._add_keyframe(frame, inp.depth, T, view, result.dynamic_share, inp.mask)
        result.keyframe = True
        new = len(self.keyframes) - 1
        self.frame_refs[frame.index] = (new, np.eye(4))
        if self.cfg.graph.enabled:
            t1 = time.perf_counter()
            self._connect_keyframe(new, k, track.T_ref_cur, track.hessian)
            T = self.keyframes[new].T_world_cam
            if self._last_tracked is not None:  # the motion model in the new frame
                self.motion.prev = self.pose(self._last_tracked)
            result.seconds["graph"] = time.perf_counter() - t1
        return T

    def _map_frame(
        self, frame: PreprocessedFrame, inp: _FrameInputs, result: FrameResult, T, first: bool
    ) -> None:
        """Inpaint the frame's dynamic region and send its mapping round (if due)."""
        color, map_depth = frame.color_rgb, inp.depth
        ic = self.cfg.inpainting
        if ic.enabled and inp.mask.any() and not first:
            t1 = time.perf_counter()
            result.inpainted = inpaint(
                frame.color_rgb,
                inp.depth,
                inp.mask,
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
            try:
                # The first round builds the map from nothing: waited for, with progress.
                reply = self.map.call("round", req, progress=self.map_progress if first else None)
                if first:
                    reply.result()
            except MappingError as exc:  # the frame is done: the error is its round's
                reply = Reply()
                reply._set(error=exc)
            if self.cfg.mapping.refine_poses:  # LocalMap: done already
                self._apply_pose_updates(reply.result())
            result.map_reply = reply

    def _keyframe_points(self) -> np.ndarray:
        """(N, 3) world points of every keyframe (every 8th pixel)."""
        return np.concatenate(
            [backproject(kf.depth_m, self.camera, kf.T_world_cam, step=8) for kf in self.keyframes]
        )

    def _rebuild_map(self) -> None:
        """A map from the keyframes alone (a checkpoint written after the mapping process
        failed before any map was saved): their box, then staged steps on all of them."""
        pts = self._keyframe_points()
        if self.cfg.map.bounds is not None:
            b = np.asarray(self.cfg.map.bounds, dtype=np.float64)
            lo, hi = b[:3], b[3:]
        else:
            lo, hi = self._bounds_of(pts)
        self.map.call("create", lo, hi)
        self.has_map = True
        self._box = (lo, hi)
        mc = self.cfg.mapping
        req = RoundRequest(
            keyframes=[(k, kf.T_world_cam.copy(), False) for k, kf in enumerate(self.keyframes)],
            current=None,
            iterations=mc.first_iters + mc.iters * len(self.keyframes),
            first=True,
        )
        self.map.call("round", req)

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
    def state(self, map_state: dict | None = None) -> SystemState:
        """Everything needed to continue exactly: map, optimiser, keyframes, poses, RNGs
        (arrays shared with the live system; :func:`~nidtools.slam.checkpoint.encode_state`
        copies them). Waits for the mapping rounds still running.

        Args:
            map_state: the map's entries to store instead of asking the map for them
                (after the mapping process failed: an older checkpoint's map, or
                :func:`empty_map_state`, from which :meth:`restore` rebuilds the map).
        """
        if map_state is None and self._grow is not None:  # the map covers every keyframe
            self.map.call("grow", *self._grow)
            self._grow = None
        return SystemState(
            map=map_state if map_state is not None else self.map.call("state").result(),
            keyframes=list(self.keyframes),
            poses=self.poses,
            frame_refs=dict(self.frame_refs),
            edges=list(self.edges),
            last_tracked=self._last_tracked,
            view_depths=dict(self.view_depths),
            view_depth_stride=VIEW_DEPTH_STRIDE,
            tracker=TrackerState(
                self.ref_keyframe,
                self.motion.prev,
                self.motion.velocity,
                self.motion.prev_timestamp_s,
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
        if not self.has_map and self.keyframes:
            self._rebuild_map()
        elif self.keyframes:  # the box the keyframes made the map grow to
            self._box = self._bounds_of(self._keyframe_points())
        self.frame_refs = dict(state.frame_refs)
        self.edges = list(state.edges)
        self._last_tracked = state.last_tracked
        self.frontend.clear()
        for k, kf in enumerate(self.keyframes):
            self.frontend.add_keyframe(k, kf)
        self.view_depths = dict(state.view_depths)
        self.motion.prev = state.tracker.prev
        self.motion.velocity = state.tracker.velocity
        self.motion.prev_timestamp_s = state.tracker.prev_timestamp_s
        self.ref_keyframe = state.tracker.ref_keyframe
        self.last_keyframe_frame = state.last_keyframe_frame
        self.next_frame = state.next_frame
        self.map_rounds = state.map_rounds
        self.finalized = state.finalized
        self.rng.bit_generator.state = state.rng
        self.generator.set_state(state.torch_generator)
