"""``nid slam --record``: a :class:`~nidtools.slam.run.observers.FrameObserver` that feeds a
:class:`~nidtools.viz.recording.SlamRecording` as the run goes (the command line hands
it to :func:`~nidtools.slam.run.pipeline.run_slam`; slam itself never imports this)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.config import VizConfig
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.tracking.frame_result import FrameResult
from nidtools.viz.recording import SlamRecording, keyframe_points


class RecordingObserver:
    """Writes a rerun recording of a slam run to ``path`` (complete or absent)."""

    def __init__(self, path: Path, cfg: VizConfig):
        self.path = Path(path)
        self.cfg = cfg
        self.rec: SlamRecording | None = None
        self.camera: PinholeCamera | None = None
        self.n_keyframes = 0
        self.count = 0
        self.committed = False

    def start(self, camera: PinholeCamera, T_out_world: np.ndarray) -> None:
        self.camera = camera
        self.rec = SlamRecording(self.path, camera, self.cfg)
        self.rec.set_output_frame(T_out_world)

    def output_frame(self, T_out_world: np.ndarray) -> None:
        assert self.rec is not None
        self.rec.set_output_frame(T_out_world)

    def frame(
        self, frame: PreprocessedFrame, result: FrameResult, keyframes: Sequence[Keyframe]
    ) -> None:
        assert self.rec is not None and result.T_world_cam is not None
        seg = result.segmenter_mask
        if seg is None:
            seg = np.zeros(frame.depth_m.shape, dtype=bool)
        union = result.mask if result.mask is not None else seg
        rep = result.inpainted
        self.rec.frame(
            frame.index,
            result.T_world_cam,
            frame.color_rgb,
            frame.depth_m,
            segmenter=seg,
            motion=union & ~seg,
            inpainted_rgb=None if rep is None else rep.color_rgb,
        )
        self.count += 1
        if len(keyframes) != self.n_keyframes:
            self.n_keyframes = len(keyframes)
            self.rec.keyframes([k.T_world_cam for k in keyframes])
        if self.count % max(self.cfg.map_every, 1) == 0:
            self._map(keyframes)

    def _map(self, keyframes: Sequence[Keyframe]) -> None:
        assert self.rec is not None and self.camera is not None
        self.rec.map_points(*keyframe_points(keyframes, self.camera))

    def finish(self, keyframes: Sequence[Keyframe]) -> list[Path]:
        """The final keyframe poses and map points, then the file into place."""
        assert self.rec is not None
        if self.count:
            self.rec.keyframes([k.T_world_cam for k in keyframes])
            self._map(keyframes)
        self.rec.close(commit=True)
        self.committed = True
        return [self.path]

    def abort(self) -> None:
        if self.rec is not None and not self.committed:
            self.rec.close(commit=False)
