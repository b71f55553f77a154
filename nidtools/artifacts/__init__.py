"""Versioned artifacts that the stages exchange: each carries a format name and version."""

from nidtools.artifacts.base import atomic_output, check_format, package_versions, sha256_file
from nidtools.artifacts.frames import (
    FRAMES_FORMAT,
    FRAMES_VERSION,
    FramesReader,
    FramesWriter,
    PreprocessedFrame,
)

__all__ = [
    "FRAMES_FORMAT",
    "FRAMES_VERSION",
    "FramesReader",
    "FramesWriter",
    "PreprocessedFrame",
    "atomic_output",
    "check_format",
    "package_versions",
    "sha256_file",
]
