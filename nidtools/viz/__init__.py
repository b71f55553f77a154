"""Rerun recordings of runs (the ``viz`` extra: ``pip install 'nidtools[viz]'``)."""

from nidtools.viz.recording import SlamRecording, keyframe_points, require_rerun

__all__ = ["SlamRecording", "keyframe_points", "require_rerun"]
