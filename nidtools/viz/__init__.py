"""Rerun recordings of runs (the ``viz`` extra: ``pip install 'nidtools[viz]'``)."""

from nidtools.viz.observer import RecordingObserver
from nidtools.viz.recording import SlamRecording, keyframe_points, require_rerun

__all__ = ["RecordingObserver", "SlamRecording", "keyframe_points", "require_rerun"]
