"""The keyframes, the frames that hang from them, and the pose graph that moves them.

Every tracked frame's pose is stored relative to a keyframe (``frame_refs``: keyframe
index and ``T_kf_frame``), so when the graph moves keyframes the frames tracked against
them follow; :meth:`KeyframeGraph.pose` gives a frame's current estimate. A new
keyframe is joined to the graph by its tracking edge and by edges to older keyframes
that overlap it (the loop candidates, measured by the tracking front-end), and then
every keyframe pose is solved by Gauss-Newton (:mod:`nidtools.slam.graph.posegraph`).
Keyframe 0 stays fixed: it anchors the map's world.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import DepthViews, PinholeCamera
from nidtools.config import GraphConfig, KeyframeConfig
from nidtools.geometry import invert_pose, rotation_angle_deg
from nidtools.slam.graph.keyframes import (
    OVERLAP_MARGIN_M,
    Keyframe,
    backproject,
    coverage_voxels,
    needs_keyframe,
)
from nidtools.slam.graph.posegraph import Edge, EdgeMeasurement, information_from_hessian, optimize

OVERLAP_POINTS = 400
"""Points of a view that overlap tests project (a regular subsample)."""

MeasureEdge = Callable[[int, int, np.ndarray], EdgeMeasurement | None]
"""(keyframe a, keyframe b, guess of T_a_b) -> the front-end's measurement, or None."""


class KeyframeGraph:
    """Keyframes (in insertion order, index = position), frame references and edges."""

    def __init__(self, camera: PinholeCamera, keyframes: KeyframeConfig, graph: GraphConfig):
        self.camera = camera
        self.keyframe_cfg = keyframes
        self.graph_cfg = graph
        self.keyframes: list[Keyframe] = []
        self.frame_refs: dict[int, tuple[int, np.ndarray]] = {}
        """Per tracked frame: its reference keyframe and ``T_kf_frame``."""
        self.edges: list[Edge] = []
        """Pose-graph constraints between keyframes."""
        self.last_keyframe_frame = -1
        """Frame index of the newest keyframe (-1: none)."""
        self._depths = DepthViews()
        """The keyframes' depths, in order, for the overlap test (the arrays themselves,
        not copies; keyframes are only ever appended)."""

    def __len__(self) -> int:
        return len(self.keyframes)

    def restore(
        self,
        keyframes: list[Keyframe],
        frame_refs: dict[int, tuple[int, np.ndarray]],
        edges: list[Edge],
        last_keyframe_frame: int,
    ) -> None:
        """Continue from a checkpoint's keyframes, frame references and edges."""
        self.keyframes = list(keyframes)
        self.frame_refs = dict(frame_refs)
        self.edges = list(edges)
        self.last_keyframe_frame = last_keyframe_frame
        self._depths = DepthViews()

    # --------------------------------------------------------------- poses
    def pose(self, frame_index: int) -> np.ndarray:
        """(4, 4) current estimate of a tracked frame's ``T_world_cam``."""
        k, T_kf_frame = self.frame_refs[frame_index]
        return self.keyframes[k].T_world_cam @ T_kf_frame

    @property
    def poses(self) -> dict[int, np.ndarray]:
        """Frame index -> current ``T_world_cam`` of every tracked frame, in order."""
        return {i: self.pose(i) for i in sorted(self.frame_refs)}

    def attach(self, frame_index: int, k: int, T_kf_frame: np.ndarray) -> None:
        """A tracked frame hangs from keyframe ``k`` at ``T_kf_frame``."""
        self.frame_refs[frame_index] = (k, T_kf_frame)

    def attach_world(self, frame_index: int, k: int, T_world_cam: np.ndarray) -> None:
        """A frame at a world pose (a lost frame's guess), kept relative to keyframe ``k``."""
        self.attach(frame_index, k, invert_pose(self.keyframes[k].T_world_cam) @ T_world_cam)

    def apply_pose_updates(self, ks: list[int], poses: list[np.ndarray]) -> None:
        """Keyframe poses refined elsewhere (the map's ``mapping.refine_poses``)."""
        for k, T_new in zip(ks, poses, strict=False):
            if np.all(np.isfinite(T_new)):
                self.keyframes[k].T_world_cam = T_new

    # ------------------------------------------------------------ overlaps
    def view_sample(self, depth_m: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
        """(<= OVERLAP_POINTS, 3) world points of a view, for overlap tests."""
        pts = backproject(depth_m, self.camera, T_world_cam, step=16)
        return pts[:: max(1, len(pts) // OVERLAP_POINTS)]

    def overlaps(self, depth_m: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
        """(keyframes,) share of a view (at a pose) that each keyframe sees."""
        return self.seen_shares(self.view_sample(depth_m, T_world_cam), len(self.keyframes))

    def seen_shares(self, points_world: np.ndarray, n: int) -> np.ndarray:
        """(n,) share of world points that each of the first ``n`` keyframes sees (in its
        image, in front, not hidden behind its depth by more than ``OVERLAP_MARGIN_M``),
        all keyframes in one compiled pass (one ``sees`` call each cost about 28 us: 11
        ms a call at 400 keyframes)."""
        for kf in self.keyframes[len(self._depths) :]:
            self._depths.append(kf.depth_m)
        if n == 0:
            return np.zeros(0)
        poses = np.stack([kf.T_world_cam for kf in self.keyframes[:n]])
        return self.camera.seen_shares(points_world, poses, self._depths, margin_m=OVERLAP_MARGIN_M)

    def points(self, step: int = 8) -> np.ndarray:
        """(N, 3) world points of every keyframe (every ``step``-th pixel)."""
        return np.concatenate(
            [backproject(kf.depth_m, self.camera, kf.T_world_cam, step) for kf in self.keyframes]
        )

    # ----------------------------------------------------------- keyframes
    def needs_keyframe(self, dynamic_share: float, overlap: float, frame_index: int) -> bool:
        """The keyframe rule (:func:`nidtools.slam.graph.keyframes.needs_keyframe`)."""
        return needs_keyframe(
            dynamic_share, overlap, frame_index - self.last_keyframe_frame, self.keyframe_cfg
        )

    def add(
        self,
        frame: PreprocessedFrame,
        depth_m: np.ndarray,
        T_world_cam: np.ndarray,
        dynamic_share: float,
        mask: np.ndarray,
    ) -> tuple[int, np.ndarray]:
        """A new keyframe of a frame's static depth at a pose; the frame hangs from it.

        Returns its index and its world points (every 8th pixel)."""
        kf = Keyframe(
            frame.index,
            frame.timestamp_s,
            frame.color_rgb,
            depth_m,
            T_world_cam.copy(),
            dynamic_share,
            mask.copy() if mask.any() else None,
        )
        pts = backproject(depth_m, self.camera, T_world_cam, step=8)
        kf.voxels = coverage_voxels(pts)
        self.keyframes.append(kf)
        self.last_keyframe_frame = frame.index
        k = len(self.keyframes) - 1
        self.attach(frame.index, k, np.eye(4))
        return k, pts

    def loop_candidates(self, new: int, ref: int) -> list[int]:
        """Older keyframes (not ``ref``) that see at least ``graph.min_overlap`` of
        keyframe ``new``, most overlap first, at most ``graph.edges``."""
        gc = self.graph_cfg
        kf = self.keyframes[new]
        seen = self.seen_shares(self.view_sample(kf.depth_m, kf.T_world_cam), new)
        shares = [(float(seen[j]), j) for j in range(new) if j != ref]
        candidates = sorted((s for s in shares if s[0] >= gc.min_overlap), reverse=True)
        return [j for _, j in candidates[: gc.edges]]

    def bundle_candidates(self, new: int, span: int) -> list[int]:
        """Older keyframes a new one's features are matched against, newest first: the
        last ``span`` and the loop candidates (``graph.min_overlap``)."""
        near = set(range(max(new - span, 0), new))
        return sorted(near | set(self.loop_candidates(new, -1)), reverse=True)

    def connect(
        self,
        new: int,
        ref: int,
        T_ref_new: np.ndarray,
        hessian: np.ndarray | None,
        measure: MeasureEdge,
    ) -> bool:
        """Pose-graph step for a new keyframe: its tracking edge, edges to the loop
        candidates that ``measure`` confirms (within ``graph.max_correction_*`` of where
        tracking put them), then Gauss-Newton on all poses. True if poses moved."""
        gc = self.graph_cfg
        if hessian is not None:
            self.edges.append(
                Edge(ref, new, T_ref_new, information_from_hessian(hessian, T_ref_new))
            )
        T_world_new = self.keyframes[new].T_world_cam
        added = 0
        for j in self.loop_candidates(new, ref):
            T_j_new = invert_pose(self.keyframes[j].T_world_cam) @ T_world_new
            edge = measure(j, new, T_j_new)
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
            return False  # a chain: the graph's optimum is where tracking put it
        poses = {k: kf.T_world_cam for k, kf in enumerate(self.keyframes)}
        for k, T in optimize(poses, self.edges, {0}, gc.iterations).items():
            self.keyframes[k].T_world_cam = T
        return True
