"""Watchers of a slam run, handed to :func:`~nidtools.slam.run.pipeline.run_slam` by its
caller: a rerun recording (:class:`nidtools.viz.RecordingObserver`), a live viewer, a
test's probe. The slam stage calls them and knows nothing of what they do, so nothing in
:mod:`nidtools.slam` imports the layers above it.

Calls come in this order: :meth:`~FrameObserver.start` once, then per tracked frame
:meth:`~FrameObserver.frame` (and :meth:`~FrameObserver.output_frame` whenever the
ground truth anchors the output frame), then :meth:`~FrameObserver.finish` when the
run's outputs are committed, or :meth:`~FrameObserver.abort` when it fails.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.camera import PinholeCamera
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.tracking.frame_result import FrameResult


class FrameObserver(Protocol):
    """Sees every tracked frame of a run; may write files of its own."""

    def start(self, camera: PinholeCamera, T_out_world: np.ndarray) -> None:
        """The run's camera and output frame (slam world -> output, (4, 4))."""
        ...

    def output_frame(self, T_out_world: np.ndarray) -> None:
        """The output frame changed (the first frame with ground truth anchored it)."""
        ...

    def frame(
        self, frame: PreprocessedFrame, result: FrameResult, keyframes: Sequence[Keyframe]
    ) -> None:
        """A tracked frame (``result.T_world_cam`` set), and the keyframes as they stand
        (read them, do not keep or change them)."""
        ...

    def finish(self, keyframes: Sequence[Keyframe]) -> list[Path]:
        """The run's outputs are committed: write and put in place what it made (the
        final keyframes given); returns the files written."""
        ...

    def abort(self) -> None:
        """The run failed: discard what was begun (a no-op after :meth:`finish`)."""
        ...
