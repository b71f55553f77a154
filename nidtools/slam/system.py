"""The SLAM state machine: one frame in, one pose out; tracking, keyframes, mapping.

The loop per frame (paper, Algorithm 1, with our tracking):

1.-3. mask, track and check the frame (:mod:`nidtools.slam.tracking.tracker`: the segmenter's
   and the motion masks, the front-end's alignment to the reference keyframe, the lost
   check and recovery); a frame no hypothesis holds keeps the motion model's guess and
   goes no further (no keyframe, no inpainting, no mapping), and from the second such
   frame in a row the model holds the camera still (:meth:`MotionModel.note_lost`);
4. insert it as a keyframe when its dynamic share plus its overlap with the reference
   is low, when its static overlap falls below a floor (a crowd), or when too long
   passed; a new keyframe is joined to older keyframes that overlap it and all
   keyframe poses are solved as a pose graph (:mod:`nidtools.slam.graph.keyframe_graph`),
   and the map's box grows to it (:mod:`nidtools.slam.mapping.map_extent`);
5. inpaint the frame's dynamic regions from the keyframes (after 4, so a new keyframe
   is stored unrepaired, with only what it measured);
6. every ``mapping.every`` frames, send a mapping round (the current frame and
   keyframes overlapping it, at their current poses) to the map, which may run in a
   process of its own (:mod:`nidtools.slam.mapping.map_server`): tracking does not wait for it;
   the map refines keyframe poses only with ``mapping.refine_poses`` (off by default).

A frame's pose is stored relative to its reference keyframe, so when the graph
moves keyframes, the frames tracked against them follow; :attr:`SlamSystem.poses` gives
the current estimate of all of them, which is what ``traj.txt`` ends up holding.
:class:`SlamSystem` only coordinates: the map is reached through one typed client
(:class:`~nidtools.slam.mapping.map_server.MapClient`), and callers talk to the system alone.
Everything the loop depends on is in :meth:`SlamSystem.state`, so a resumed run
continues exactly where the checkpoint was taken.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import torch

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.errors import ConfigError
from nidtools.slam.alignment.frame_depth import measured_depth
from nidtools.slam.graph.bundle import LocalBundle
from nidtools.slam.graph.keyframe_graph import KeyframeGraph
from nidtools.slam.graph.keyframes import Keyframe, backproject
from nidtools.slam.mapping.inpaint import InpaintResult, inpaint
from nidtools.slam.mapping.map_extent import MapExtent
from nidtools.slam.mapping.map_server import (
    LocalMap,
    MapClient,
    MappingError,
    Progress,
    Reply,
    RoundResult,
)
from nidtools.slam.mapping.maps import map_config
from nidtools.slam.mapping.remote_map import RemoteMap
from nidtools.slam.mapping.rounds import RoundPlanner
from nidtools.slam.state import SystemState
from nidtools.slam.tracking.frame_result import FrameResult
from nidtools.slam.tracking.frontends import TrackResult, build_frontend
from nidtools.slam.tracking.tracker import FrameInputs, FrameTracker, segmenter_mask

__all__ = ["FrameResult", "SlamSystem"]

MIN_VALID_SHARE = 0.01
"""Frames with less valid (static) depth than this are skipped."""
VIEW_DEPTH_STRIDE = 8
"""Every tracked frame keeps its depth subsampled by this much, for extract-mesh's
visibility culling (a 640x480 frame: 80x60 half floats, 9.6 kB)."""


class SlamSystem:
    """Tracking and mapping over a stream of :class:`PreprocessedFrame`."""

    def __init__(
        self,
        camera: PinholeCamera,
        cfg: SlamConfig,
        mapping_process: bool = False,
        mapping_threads: int = 1,
        stop_requested: Callable[[], bool] | None = None,
        map_progress: Progress | None = None,
    ):
        """
        Args:
            mapping_process: map in a process of its own beside tracking (see
                :mod:`nidtools.slam.mapping.map_server`); ignored when the map feeds back into
                tracking (neural tracking steps, keyframe poses refined by the map),
                which needs each round finished before the next frame.
            mapping_threads: torch threads of that process.
            stop_requested: whether the run was asked to stop (SIGINT, SIGTERM): waits
                for that process then end within seconds.
            map_progress: called with (steps done, steps) while the first round builds
                the map (which the first frame waits for).
        """
        if not cfg.tracking.prealign and cfg.tracking.neural_iters <= 0:
            raise ConfigError(
                "slam.tracking.prealign=false tracks by the neural steps alone: "
                "set slam.tracking.neural_iters > 0 too"
            )
        cfg = dataclasses.replace(cfg, map=map_config(cfg.map))  # the kind's own keys checked
        self.camera = camera
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        """Tracking and keyframe selection for mapping (this process)."""
        self.generator = torch.Generator().manual_seed(cfg.seed)
        feedback = cfg.tracking.neural_iters > 0 or cfg.mapping.refine_poses
        self.map: MapClient = (
            RemoteMap(camera, cfg, mapping_threads, stop_requested=stop_requested)
            if mapping_process and not feedback
            else LocalMap(camera, cfg)
        )
        self.map_progress = map_progress
        self.graph = KeyframeGraph(camera, cfg.keyframes, cfg.graph)
        self.extent = MapExtent(cfg.map)
        self.frontend = build_frontend(camera, cfg.tracking)
        self.bundle = (
            LocalBundle(camera, cfg.bundle, cfg.tracking.features)
            if cfg.bundle.at != "none" and cfg.graph.enabled
            else None
        )
        self.tracker = FrameTracker(
            camera,
            cfg,
            self.frontend,
            self.graph,
            self.extent,
            self.map.scene_map,
            self.rng,
            self.generator,
        )
        self.rounds = RoundPlanner(camera, cfg.mapping, self.graph, self.extent, self.rng)
        self.has_map = False
        self._last_tracked: int | None = None
        self.view_depths: dict[int, np.ndarray] = {}
        self.next_frame = 0
        self.finalized = False
        """Whether the after-the-last-frame mapping pass has run."""
        self.rounds_dropped = 0
        """Mapping rounds dropped in this call (``slam.pace: realtime``)."""
        self.inpaint_every_frame = False
        """Inpaint frames that send no mapping round too (a caller shows or saves every
        frame's repair: ``--save-inpainted``, a recording); otherwise only a frame whose
        round is sent is inpainted, since the repair only feeds mapping."""

    # ------------------------------------------------------------ what callers read
    @property
    def keyframes(self) -> list[Keyframe]:
        return self.graph.keyframes

    @property
    def poses(self) -> dict[int, np.ndarray]:
        """Frame index -> current ``T_world_cam`` of every tracked frame, in order."""
        return self.graph.poses

    @property
    def maps_in_background(self) -> bool:
        """Whether mapping runs in a process of its own beside tracking."""
        return self.map.background

    @property
    def map_wait_seconds(self) -> float:
        """Time tracking spent waiting for the mapping process."""
        return self.map.wait_seconds

    @property
    def mapping_peak_rss_mb(self) -> float:
        """Peak memory of the mapping process (0 when mapping ran here; after close)."""
        return self.map.peak_rss_mb

    @property
    def budget_bytes(self) -> int:
        return self.extent.budget_bytes

    @property
    def growth_refused(self) -> int:
        return self.extent.growth_refused

    def dynamic_mask(self, frame: PreprocessedFrame) -> np.ndarray:
        """(H, W) bool: the segmenter's dynamic pixels as this run uses them (none with
        ``use_masks`` off)."""
        return segmenter_mask(frame, self.cfg.use_masks)

    def static_depth(self, frame: PreprocessedFrame) -> np.ndarray:
        """Revised depth with dynamic and non-finite pixels set to 0 (= not used)."""
        return np.where(self.dynamic_mask(frame), np.float32(0), measured_depth(frame))

    # --------------------------------------------------------------- the loop
    def process(self, frame: PreprocessedFrame, late: bool = False) -> FrameResult:
        """Track (and map) one frame; frames must come in order.

        ``late`` (``slam.pace: realtime``): the camera has delivered a newer frame
        already, so a non-keyframe's mapping round is dropped rather than waited for."""
        t0 = time.perf_counter()
        self.next_frame = frame.index + 1
        first = not self.has_map
        # The first frame's in numpy: its compiled loops start after its round is sent.
        inp = FrameInputs.of(frame, self.cfg.use_masks, compiled=not first)
        result = FrameResult(
            frame.index, frame.timestamp_s, None, dynamic_share=float(inp.mask.mean())
        )
        if np.count_nonzero(inp.depth) < MIN_VALID_SHARE * inp.depth.size:
            result.skipped = "no valid static depth"
            return result
        trusted = True
        if first:
            T = self._start_map(frame, inp, result)
        else:
            tracked = self.tracker.track_frame(frame, inp, result)
            track, k = tracked.track, tracked.ref
            result.dynamic_share = float(inp.mask.mean())
            result.overlap = track.overlap
            result.track_loss = track.neural_loss
            result.seconds["track"] = time.perf_counter() - t0 - result.seconds.get("motion", 0.0)
            trusted = not result.lost or bool(result.recovered)
            if trusted:
                T = self._place(frame, inp, result, track, k, tracked.view_current)
            else:  # lost: the motion model's guess, kept out of keyframes and map
                T = self.tracker.motion.predict()
                self.graph.attach_world(frame.index, k, T)
        self.tracker.motion.accept(T, frame.timestamp_s)
        self.tracker.motion.note_lost(not trusted)
        self._last_tracked = frame.index
        result.T_world_cam = T
        result.mask = inp.mask if inp.mask.any() else None
        result.segmenter_mask = inp.segmenter if inp.segmenter.any() else None
        if trusted:
            stride = VIEW_DEPTH_STRIDE
            self.view_depths[frame.index] = inp.depth[::stride, ::stride].astype(np.float16)
        if trusted and not first:  # (the first frame's round went with the new map)
            maps = frame.index % max(self.cfg.mapping.every, 1) == 0
            if maps and self._drops_round(result, late):
                result.map_dropped = True
                self.rounds_dropped += 1
                maps = False
            if maps or self.inpaint_every_frame:
                self._inpaint(frame, inp, result, T)
            if maps:
                self._send_round(frame, inp, result, T)
        return result

    def _drops_round(self, result: FrameResult, late: bool) -> bool:
        """``slam.pace: realtime``: drop a non-keyframe's round while mapping is busy
        beside tracking, or (mapping here, on one thread) when tracking is late."""
        if self.cfg.pace != "realtime" or result.keyframe:
            return False
        return self.map.busy() if self.map.background else late

    def _start_map(self, frame: PreprocessedFrame, inp: FrameInputs, result: FrameResult):
        """The first frame: the map's box, the first keyframe and the round that builds
        the map from it, waited for; returns the frame's pose.

        The front-end's view of the frame is made while the mapping process builds the
        map: the view's compiled loops are the process's first, which pay numba's
        start-up (:mod:`nidtools.jit`), and its inputs are made in numpy for that. With
        numba's start-up in the mapping process's server too, alternating four times
        with the code before: fr1/xyz (10 frames) first frame mapped 2.04-2.53 ->
        1.61-2.08 s, the run 3.04-3.57 -> 2.69-3.33 s; the crowd on fr1/rpy to frame
        60 1.39-1.67 against 2.10-2.41 s (the whole run 8.40-9.84 against 9.01-10.40)."""
        t0 = time.perf_counter()
        # The map's world is the ground truth's when the first frame has it.
        T = frame.T_world_cam.copy() if frame.T_world_cam is not None else np.eye(4)
        pts = None if self.extent.fixed else backproject(inp.depth, self.camera, T, step=8)
        self.map.create(*self.extent.start(pts))
        self.has_map = True
        k = self._new_keyframe(frame, inp, T, result.dynamic_share)
        result.keyframe = True
        reply = self._send_round(frame, inp, result, T, first=True)
        inp.new_view(self.frontend, frame.color_rgb)  # (tracking makes the others')
        self.frontend.add_keyframe(k, self.graph.keyframes[k], inp.view)
        result.seconds["track"] = time.perf_counter() - t0
        self.tracker.warm_up(frame, inp, k)
        if self.cfg.inpainting.enabled and self.cfg.use_masks:  # its loops too, on a pixel
            one = np.zeros_like(inp.mask)
            one.flat[0] = True
            self._inpainted(frame, inp.depth, inp.mask if inp.mask.any() else one, T)
        try:
            reply.result()
        except MappingError as exc:  # the frame is done: the error is its round's
            result.map_reply = Reply.failed(exc)
        return T

    def _add_keyframe(self, frame, inp: FrameInputs, T, dynamic_share: float, view) -> int:
        """A new keyframe (:meth:`_new_keyframe`), given to the front-end too (``view``:
        its view, or None to have it made from the keyframe)."""
        k = self._new_keyframe(frame, inp, T, dynamic_share)
        self.frontend.add_keyframe(k, self.graph.keyframes[k], view)
        return k

    def _new_keyframe(self, frame, inp: FrameInputs, T, dynamic_share: float) -> int:
        """A new keyframe in the graph, the tracking reference and the map, the map's box
        grown to it (not yet the front-end's)."""
        k, pts = self.graph.add(frame, inp.depth, T, dynamic_share, inp.mask)
        kf = self.graph.keyframes[k]
        self.tracker.ref_keyframe = k
        self.map.add_keyframe(k, kf.color_rgb, kf.depth_m)
        self.extent.cover(pts, frame.index)
        return k

    def _place(
        self,
        frame: PreprocessedFrame,
        inp: FrameInputs,
        result: FrameResult,
        track: TrackResult,
        k: int,
        view_current: bool,
    ) -> np.ndarray:
        """A trusted track: a new keyframe (and pose-graph step) or a frame relative to
        its reference; returns its pose."""
        T = track.T_world_cam
        if not self.graph.needs_keyframe(result.dynamic_share, track.overlap, frame.index):
            self.tracker.ref_keyframe = k
            self.graph.attach(frame.index, k, track.T_ref_cur)
            return T
        view = inp.view if view_current else None  # else made from the keyframe when needed
        new = self._add_keyframe(frame, inp, T, result.dynamic_share, view)
        result.keyframe = True
        if self.cfg.graph.enabled:
            t1 = time.perf_counter()
            self.graph.connect(new, k, track.T_ref_cur, track.hessian, self.frontend.relative_pose)
            if self.bundle is not None and self.cfg.bundle.at == "keyframes":
                bc = self.cfg.bundle
                g = self.graph
                self.bundle.associate(new, g.keyframes, g.bundle_candidates(new, bc.span))
                window = list(range(max(new - bc.window + 1, 0), new + 1))
                self.bundle.adjust(window, g.keyframes, g.edges)
            T = self.graph.keyframes[new].T_world_cam
            if self._last_tracked is not None:  # the motion model in the new frame
                self.tracker.motion.prev = self.graph.pose(self._last_tracked)
            result.seconds["graph"] = time.perf_counter() - t1
        return T

    def _inpaint(self, frame, inp: FrameInputs, result: FrameResult, T) -> None:
        """Repair the frame's dynamic region from the keyframes (``result.inpainted``)."""
        ic = self.cfg.inpainting
        if not ic.enabled or not inp.mask.any():
            return
        t1 = time.perf_counter()
        result.inpainted = self._inpainted(frame, inp.depth, inp.mask, T)
        result.seconds["inpaint"] = time.perf_counter() - t1

    def _inpainted(self, frame, depth_m: np.ndarray, mask: np.ndarray, T) -> InpaintResult:
        ic = self.cfg.inpainting
        return inpaint(
            frame.color_rgb,
            depth_m,
            mask,
            T,
            self.camera,
            self.graph.keyframes,
            ic.max_keyframes,
            ic.occlusion_margin_m,
        )

    def _send_round(
        self, frame, inp: FrameInputs, result: FrameResult, T, first: bool = False
    ) -> Reply[RoundResult]:
        """Send the frame's mapping round; returns its reply (``result.map_reply`` too).
        The first builds the map from nothing, with progress (its caller waits for it)."""
        rep = result.inpainted
        color = frame.color_rgb if rep is None else rep.color_rgb
        depth = inp.depth if rep is None else rep.depth_m
        req, result.selection = self.rounds.for_frame(color, depth, T, result.keyframe, first)
        try:
            reply = self.map.round(req, self.map_progress if first else None)
        except MappingError as exc:  # the frame is done: the error is its round's
            reply = Reply.failed(exc)
        if self.cfg.mapping.refine_poses:  # LocalMap: done already
            done = reply.result()
            self.graph.apply_pose_updates(done.refined, done.stats.pose_updates)
        result.map_reply = reply
        return reply

    def _rebuild_map(self) -> None:
        """A map from the keyframes alone (a checkpoint written after the mapping process
        failed before any map was saved): their box, then staged steps on all of them."""
        pts = None if self.extent.fixed else self.graph.points()
        self.map.create(*self.extent.start(pts))
        self.has_map = True
        mc = self.cfg.mapping
        self.map.round(self.rounds.all_keyframes(mc.first_iters + mc.iters * len(self.graph), True))

    def finish_tracking(self) -> None:
        """After the last frame: the bundle adjustment over every keyframe
        (``slam.bundle.at`` ``end`` or ``keyframes``), once per run however often it is
        resumed; the frames hanging from the keyframes follow them."""
        b = self.bundle
        if b is None or b.finalized or len(self.graph) < 2:
            return
        g, bc = self.graph, self.cfg.bundle
        for k in range(b.associated, len(g)):
            b.associate(k, g.keyframes, g.bundle_candidates(k, bc.span))
        b.adjust(list(range(len(g))), g.keyframes, g.edges)
        b.finalized = True
        if self._last_tracked is not None:
            self.tracker.motion.prev = g.pose(self._last_tracked)

    def finish_map(self) -> Reply | None:
        """After the last frame: ``mapping.final_iters`` steps on all keyframes at once
        (once per run, however often it is resumed)."""
        iters = self.cfg.mapping.final_iters
        if self.finalized or iters <= 0 or not self.graph.keyframes:
            return None
        self.finalized = True
        return self.map.round(self.rounds.all_keyframes(iters))

    def drain(self) -> None:
        """Wait until the map has answered every request sent."""
        self.map.drain()

    def close(self) -> None:
        """Stop the mapping process (if any) after what it was sent."""
        self.map.close()

    # --------------------------------------------------------------- state
    def state(self, map_state: dict | None = None) -> SystemState:
        """Everything needed to continue exactly: map, optimiser, keyframes, poses, RNGs
        (arrays shared with the live system; :func:`~nidtools.slam.run.checkpoint.encode_state`
        copies them). Waits for the mapping rounds still running.

        Args:
            map_state: the map's entries to store instead of asking the map for them
                (after the mapping process failed: an older checkpoint's map, or
                :func:`empty_map_state`, from which :meth:`restore` rebuilds the map).
        """
        if map_state is None:  # the map covers every keyframe
            self._grow_pending()
        return self._state(map_state if map_state is not None else self.map.state().result())

    def state_later(self) -> tuple[SystemState, Reply[dict]]:
        """:meth:`state` without waiting for the map (``slam.pace: realtime``, whose
        tracking must not stop for it): the tracking side as it is now, its ``map`` still
        empty, and the reply that brings the map's entries once the rounds sent before
        are done. Keyframes are copied (the pose graph moves their poses later); the rest
        is replaced, not changed, by the live system."""
        self._grow_pending()
        reply = self.map.state()
        state = self._state({})
        state.keyframes = [dataclasses.replace(kf) for kf in state.keyframes]
        return state, reply

    def _grow_pending(self) -> None:
        grow = self.extent.take_pending()
        if grow is not None:
            self.map.grow(*grow)

    def _state(self, map_state: dict) -> SystemState:
        g = self.graph
        return SystemState(
            map=map_state,
            keyframes=list(g.keyframes),
            poses=g.poses,
            frame_refs=dict(g.frame_refs),
            edges=list(g.edges),
            last_tracked=self._last_tracked,
            view_depths=dict(self.view_depths),
            view_depth_stride=VIEW_DEPTH_STRIDE,
            tracker=self.tracker.state(),
            last_keyframe_frame=g.last_keyframe_frame,
            next_frame=self.next_frame,
            map_rounds=self.rounds.rounds,
            finalized=self.finalized,
            rng=dict(self.rng.bit_generator.state),
            torch_generator=self.generator.get_state(),
            bundle=None if self.bundle is None else self.bundle.state(),
        )

    def restore(self, state: SystemState) -> None:
        """Continue from a :meth:`state` (of a system with the same camera and config).

        The keyframes and arrays are taken over, not copied: pass a state decoded from
        a checkpoint, or one no other system goes on using."""
        g = self.graph
        self.map.load(state.map)
        self.has_map = state.map["map"] is not None
        g.restore(state.keyframes, state.frame_refs, state.edges, state.last_keyframe_frame)
        self.frontend.clear()
        for k, kf in enumerate(g.keyframes):
            self.map.add_keyframe(k, kf.color_rgb, kf.depth_m)
            self.frontend.add_keyframe(k, kf)
        if not self.has_map and g.keyframes:
            self._rebuild_map()
        elif g.keyframes:  # the box the keyframes made the map grow to
            self.extent.restore(g.points())
        self.tracker.restore(state.tracker)
        self._last_tracked = state.last_tracked
        self.view_depths = dict(state.view_depths)
        self.next_frame = state.next_frame
        self.rounds.rounds = state.map_rounds
        self.finalized = state.finalized
        self.rng.bit_generator.state = state.rng
        self.generator.set_state(state.torch_generator)
        if self.bundle is not None and state.bundle is not None:
            self.bundle.restore(state.bundle)
