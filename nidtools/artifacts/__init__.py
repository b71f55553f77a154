"""Versioned artifacts that the stages exchange: each carries a format name and version.

The names below load their module when first used, so that a light module of the
package (``lock``, ``base``) can be imported without the frames reader's h5py and numba
(``nid slam`` refuses a busy folder before its heavy imports that way)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nidtools.artifacts.base import atomic_output, check_format, package_versions, sha256_file
    from nidtools.artifacts.frames import (
        FRAMES_FORMAT,
        FRAMES_VERSION,
        FramesReader,
        FramesWriter,
        PreprocessedFrame,
    )

_HOMES = {
    "atomic_output": "base",
    "check_format": "base",
    "package_versions": "base",
    "sha256_file": "base",
    "FRAMES_FORMAT": "frames",
    "FRAMES_VERSION": "frames",
    "FramesReader": "frames",
    "FramesWriter": "frames",
    "PreprocessedFrame": "frames",
}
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


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(f"nidtools.artifacts.{_HOMES[name]}"), name)
    raise AttributeError(f"module 'nidtools.artifacts' has no attribute {name!r}")
