"""Tracking one frame: its masks, the front-end's alignment, motion masks, the lost check
and recovery (steps 1-3 of :mod:`nidtools.slam.system`'s loop).

1. the frame's dynamic pixels (the refined mask) and invalid depth are dropped, and
   the movers the motion masks find from the predicted pose
   (:mod:`nidtools.slam.tracking.motion_masks`;
   not after a lost frame, whose prediction is a held guess);
2. the frame is tracked against its reference keyframe with the configured front-end
   (:mod:`nidtools.slam.tracking.frontends`; one coarser pyramid level first when frames were
   dropped before it, ``slam.tracking.wide_levels``), optionally refined by neural steps
   against the map; motion masks again from the tracked pose, and the frame tracked
   again without what they add;
3. the estimate is checked (:mod:`nidtools.slam.tracking.lost`): a jump, too little static
   overlap, a disagreement with the features, or a view the map's budget could not
   grow to marks the frame lost, and it is tracked again from other hypotheses (the
   keyframes that overlap its predicted view most, from the motion guess and, with
   features, from PnP).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.geometry import invert_pose, orthonormalize_pose
from nidtools.slam.alignment.frame_depth import (
    kernel_dtype,
    measured_and_masked,
    measured_and_masked_numpy,
)
from nidtools.slam.graph.keyframe_graph import KeyframeGraph
from nidtools.slam.mapping.map_extent import MapExtent
from nidtools.slam.mapping.maps import SceneMap
from nidtools.slam.tracking.frame_result import FrameResult
from nidtools.slam.tracking.frontends import FrameView, Frontend, TrackResult
from nidtools.slam.tracking.lost import lost_reason
from nidtools.slam.tracking.motion_masks import load_compiled, motion_mask, warp_slack_px
from nidtools.slam.tracking.motion_model import MotionModel, TrackerState
from nidtools.slam.tracking.neural_tracking import refine_pose


def segmenter_mask(frame: PreprocessedFrame, use_masks: bool) -> np.ndarray:
    """(H, W) bool: the pixels the segmenter marked dynamic (none with ``use_masks`` off)."""
    if not use_masks or frame.mask is None:
        return np.zeros(frame.depth_m.shape, dtype=bool)
    return frame.mask


@dataclass
class FrameInputs:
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
    """The front-end's view of the frame (under ``view_mask``)."""
    view_mask: np.ndarray | None = None
    """The mask ``view`` was made under: ``mask`` itself, or an earlier one."""

    def new_view(self, frontend: Frontend, color_rgb: np.ndarray) -> None:
        """``view`` made for the current ``mask`` (from the earlier view, if any)."""
        self.view = frontend.view(color_rgb, self.depth, self.mask, self.view)
        self.view_mask = self.mask

    @property
    def view_fits_mask(self) -> bool:
        """Whether ``view`` was made under ``mask`` (masks are replaced, never edited)."""
        return self.view is not None and self.view_mask is self.mask

    @classmethod
    def of(cls, frame: PreprocessedFrame, use_masks: bool, compiled: bool = True) -> FrameInputs:
        """``compiled=False``: numpy's passes instead of the compiled loop (the same
        arrays; a few ms more at 640x480), where a process's first compiled loop and
        numba's start-up with it (:mod:`nidtools.jit`) would hold up what waits for it."""
        mask = segmenter_mask(frame, use_masks)
        split = measured_and_masked if compiled else measured_and_masked_numpy
        measured, depth = split(kernel_dtype(frame.depth_m), mask)
        return cls(measured, mask, depth, mask, depth)


@dataclass
class Tracked:
    """A frame's tracking outcome: the estimate, its reference keyframe, whether
    ``FrameInputs.view`` is the view under the final mask."""

    track: TrackResult
    ref: int
    view_current: bool


class FrameTracker:
    """Tracks frames after the first against the keyframe graph (owns the front-end,
    the motion model and the reference keyframe)."""

    def __init__(
        self,
        camera: PinholeCamera,
        cfg: SlamConfig,
        frontend: Frontend,
        graph: KeyframeGraph,
        extent: MapExtent,
        scene_map: Callable[[], SceneMap | None],
        rng: np.random.Generator,
        generator: torch.Generator,
    ):
        """
        Args:
            scene_map: the map in this process, for neural tracking steps (None where
                it lives in a mapping process; those steps keep mapping here).
            rng, generator: tracking's random generators (the neural steps' rays).
        """
        self.camera = camera
        self.cfg = cfg
        self.frontend = frontend
        self.graph = graph
        self.extent = extent
        self.scene_map = scene_map
        self.rng = rng
        self.generator = generator
        self.motion = MotionModel()
        self.ref_keyframe = -1
        """The keyframe the next frame is tracked against."""

    def state(self) -> TrackerState:
        """The reference keyframe and the motion model, for a checkpoint."""
        m = self.motion
        return TrackerState(
            self.ref_keyframe,
            m.prev,
            m.velocity,
            m.prev_timestamp_s,
            m.velocity_gap_s,
            m.lost_run,
        )

    def restore(self, state: TrackerState) -> None:
        self.ref_keyframe = state.ref_keyframe
        self.motion.prev = state.prev
        self.motion.velocity = state.velocity
        self.motion.prev_timestamp_s = state.prev_timestamp_s
        self.motion.velocity_gap_s = state.velocity_gap_s
        self.motion.lost_run = state.lost_run

    @property
    def motion_on(self) -> bool:
        """Motion masks run unless off, or masking is off altogether (the static baseline)."""
        return self.cfg.motion.enabled and self.cfg.use_masks

    # --------------------------------------------------------------- one frame
    def track_frame(
        self, frame: PreprocessedFrame, inp: FrameInputs, result: FrameResult
    ) -> Tracked:
        """Masks, tracking, motion masks and the lost check of a frame after the first;
        ``result.lost`` (and ``result.recovered``) say whether the track is trusted."""
        t0 = time.perf_counter()
        self.motion.at(frame.timestamp_s)
        if self.cfg.tracking.reference == "oldest":
            self._choose_reference(inp.depth)
        k = self.ref_keyframe
        wide = self._wide()
        views, slack = [], 0.0
        if self.motion_on:
            views = self._motion_views(k)
            slack = self._warp_slack()
            # Movers the segmenter missed, seen from the predicted pose, are kept out of
            # the first alignment already: they would pull it off. Not after a lost
            # frame: the prediction is then a held guess, and from a wrong pose the static
            # background itself looks moved (10 cm and 8 deg off, half of a static room is
            # flagged; on the crowds at the sensor's rate a lost track masked 30-55% more
            # of the view and was rarely found again). The check at the tracked pose runs.
            if self.motion.lost_run == 0:
                pre = motion_mask(
                    inp.measured, self.motion.predict(), views, self.camera, self.cfg.motion, slack
                )
                pre &= ~inp.mask
                if pre.any():
                    inp.mask = inp.mask | pre
                    inp.depth = np.where(pre, np.float32(0), inp.depth)
            result.seconds["motion"] = time.perf_counter() - t0
        if not inp.view_fits_mask:  # made here, once the first mask is known
            inp.new_view(self.frontend, frame.color_rgb)
        track = self._track(frame, inp, k, self.motion.predict(), wide)
        current = True
        if self.motion_on:
            t1 = time.perf_counter()
            track, motion, current = self._motion_and_retrack(
                frame, inp, track, k, views, slack, wide
            )
            result.motion_share = float(motion.mean())
            result.seconds["motion"] += time.perf_counter() - t1
        result.lost = self._lost_reason(frame, inp, track)
        if result.lost:
            t1 = time.perf_counter()
            found = self._recover(frame, inp, k, wide)
            if found is not None:
                track, k, result.recovered = found
            result.seconds["recover"] = time.perf_counter() - t1
        return Tracked(track, k, current)

    def warm_up(self, frame: PreprocessedFrame, inp: FrameInputs, k: int) -> None:
        """Run the compiled loops the next frames run, on the first frame (keyframe
        ``k``, tracked against itself) while the first map is built, and drop what they
        give: a loop's first call in a process loads its machine code (numba's cache),
        which the second frame paid, 60-90 ms, three frames dropped at the sensor's
        rate (``slam.pace: realtime``). No state changes: no pose, no random draw.
        (Inpainting's loops: :meth:`SlamSystem._start_map`.)"""
        kf = self.graph.keyframes[k]
        T = kf.T_world_cam
        FrameInputs.of(frame, self.cfg.use_masks)
        if self.motion_on:
            motion_mask(inp.measured, T, self._motion_views(k), self.camera, self.cfg.motion, 0.0)
            load_compiled(inp.measured, self.cfg.motion)
        assert inp.view is not None
        track = self.frontend.track(inp.view, k, T, T)
        self.frontend.overlap(inp.view, k, track.T_ref_cur)
        self.graph.overlaps(inp.depth, T)

    # --------------------------------------------------------------- helpers
    def _choose_reference(self, depth: np.ndarray) -> None:
        """Make the oldest keyframe that sees (nearly) as much of the predicted view as
        the best one the tracking reference (``tracking.reference: oldest``)."""
        shares = self.graph.overlaps(depth, self.motion.predict())
        if shares.max() <= 0:
            return
        self.ref_keyframe = int(
            np.flatnonzero(shares >= self.cfg.tracking.reference_ratio * shares.max())[0]
        )

    def _motion_views(self, ref_index: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """(static depth, pose) of the keyframes that predict the frame for motion masks."""
        first = max(ref_index - self.cfg.motion.keyframes + 1, 0)
        kfs = self.graph.keyframes[first : ref_index + 1]
        return [(kf.depth_m, kf.T_world_cam) for kf in kfs]

    def _warp_slack(self) -> float:
        """Pixels a warp into the frame may be off, from the camera's rotation between
        the last two tracked frames, scaled to this frame's time gap as the prediction is
        (:meth:`MotionModel.step`, :func:`nidtools.slam.tracking.motion_masks.warp_slack_px`);
        not from
        the frame's own estimate, whose error would widen its own tolerance."""
        return warp_slack_px(self.motion.step(), self.camera, self.cfg.motion)

    def _wide(self) -> bool:
        """Whether the frame being tracked comes so long after the last tracked one that
        its alignment takes the wider pyramid (``slam.tracking.wide_levels``)."""
        tc, gap_s = self.cfg.tracking, self.motion.gap_s
        return tc.wide_levels > 0 and gap_s is not None and gap_s > tc.wide_after_s

    def _track(
        self,
        frame: PreprocessedFrame,
        inp: FrameInputs,
        k: int,
        T_world_guess: np.ndarray,
        wide: bool = False,
    ) -> TrackResult:
        """The frame (under ``inp.mask``) tracked against keyframe ``k`` from a guess: the
        front-end's estimate, then the neural steps against the map if configured.
        ``wide``: :meth:`_wide`."""
        assert inp.view is not None
        tc = self.cfg.tracking
        T_world_ref = self.graph.keyframes[k].T_world_cam
        if tc.prealign:
            track = self.frontend.track(inp.view, k, T_world_ref, T_world_guess, wide)
        else:  # NICE-SLAM / NID-SLAM: the neural steps start from the motion model
            track = TrackResult(T_world_guess, invert_pose(T_world_ref) @ T_world_guess, 0.0)
        if tc.neural_iters > 0:
            nmap = self.scene_map()
            assert nmap is not None  # map feedback keeps mapping in this process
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

    def _mask_out(self, frame: PreprocessedFrame, inp: FrameInputs, mask: np.ndarray) -> None:
        """Use ``mask`` (a superset of the segmenter's) from now on, with a new view."""
        inp.mask = mask
        inp.depth = np.where(mask, np.float32(0), inp.segmenter_depth)
        inp.new_view(self.frontend, frame.color_rgb)

    def _motion_and_retrack(
        self,
        frame: PreprocessedFrame,
        inp: FrameInputs,
        track: TrackResult,
        k: int,
        views,
        slack,
        wide: bool,
    ) -> tuple[TrackResult, np.ndarray, bool]:
        """Add the motion mask (:mod:`nidtools.slam.tracking.motion_masks`) to the segmenter's
        and track
        the frame again without it, while that adds pixels (``slam.motion``).

        ``views``: :meth:`_motion_views`; ``slack``: :meth:`_warp_slack`; ``wide``:
        :meth:`_wide`. Updates
        ``inp`` to the final mask; returns (track, the motion-only mask, whether
        ``inp.view`` is the view under the final mask).
        """
        mc = self.cfg.motion
        motion = np.zeros_like(inp.segmenter)
        for attempt in range(mc.max_retracks + 1):
            found = motion_mask(inp.measured, track.T_world_cam, views, self.camera, mc, slack)
            found &= ~inp.segmenter
            # Counted against what motion found so far, not against the mask the
            # alignment used: the prediction's finds mostly equal these (205 of 206
            # retracks on the static synthetic loop, 29 of 31 on the crowd from 600), yet
            # tracking again without only what is confirmed here moves such frames 0.5-1.2
            # mm, and skipping it took the crowd from 600 from 2.27 to 3.47-3.53 cm ATE
            # (counting pixels added or dropped alike: 3.47); over ten start frames
            # (bench/bench_spread.py) its mean went 2.88 -> 3.34 cm, the first 200's
            # 3.74 -> 3.70 (2026-12-22, before seeds_in_view).
            added = np.count_nonzero(found & ~motion)
            motion |= found
            if added < mc.retrack_share * motion.size or attempt == mc.max_retracks:
                break
            self._mask_out(frame, inp, inp.segmenter | motion)
            track = self._track(frame, inp, k, self.motion.predict(), wide)
        # The final mask is what the check at the tracked pose found (the prediction's
        # finds are dropped); the view is not rebuilt for it: only a keyframe needs it.
        # A view made under the prediction's finds still counts as current when the
        # check at the tracked pose found nothing, so a keyframe made from the frame keeps
        # it as its pyramid: those finds stay out of the keyframe's alignments, though not
        # out of its depth and mask (a pyramid the cache drops is remade from those).
        # Making the two agree that way (only the final mask) was measured: fr3/walking_xyz
        # (8 frames at 160x120, people, no segmenter) 3.1 -> 13.9 cm ATE.
        current = not motion.any()
        inp.mask = inp.segmenter | motion
        inp.depth = np.where(inp.mask, np.float32(0), inp.segmenter_depth)
        return track, motion, current

    def _recover(
        self, frame: PreprocessedFrame, inp: FrameInputs, failed: int, wide: bool
    ) -> tuple[TrackResult, int, str] | None:
        """Track a lost frame again from other hypotheses: the keyframes that overlap its
        predicted view most (``tracking.lost.hypotheses``), from the motion guess (and,
        with a feature front-end, from PnP), and keyframe ``failed`` from the last
        trusted pose (the camera stood still). The hypothesis that passes
        :func:`lost_reason` with the most overlap wins; None if none passes."""
        predicted = self.motion.predict()
        shares = self.graph.overlaps(inp.depth, predicted)
        order = [int(j) for j in np.argsort(-shares, kind="stable") if shares[j] > 0]
        tries = [(j, predicted, "motion") for j in order if j != failed]
        tries = tries[: self.cfg.tracking.lost.hypotheses]
        assert self.motion.prev is not None
        tries.append((failed, self.motion.prev, "still"))
        best: tuple[TrackResult, int, str] | None = None
        for j, guess, name in tries:
            track = self._track(frame, inp, j, guess, wide)
            if self._lost_reason(frame, inp, track):
                continue
            if best is None or track.overlap > best[0].overlap:
                how = track.start if track.start.startswith("features") else name
                best = (track, j, f"keyframe {j} from {how}")
        return best

    def _lost_reason(self, frame: PreprocessedFrame, inp: FrameInputs, track: TrackResult) -> str:
        why = lost_reason(track, self.motion.prev, self.motion.gap_s, self.cfg.tracking)
        # A view the map could not grow to (a runaway track) is not trusted either.
        if not why and self.extent.growing:
            if not self.extent.fits(self.graph.view_sample(inp.depth, track.T_world_cam)):
                why = f"outside the map's budget ({self.extent.budget_bytes / 1e6:.0f} MB)"
        return why
