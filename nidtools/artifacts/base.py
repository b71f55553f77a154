"""What every artifact shares: atomic writes, format/version checks, provenance."""

from __future__ import annotations

import hashlib
import os
from importlib import metadata
from pathlib import Path
from typing import Any

from nidtools.atomic import (  # re-exported: the artifacts' writers use them from here
    AtomicFile,
    atomic_output,
    check_writable,
    current_umask,
    write_error,
)
from nidtools.errors import ArtifactError

__all__ = [
    "AtomicFile",
    "atomic_output",
    "check_format",
    "check_writable",
    "current_umask",
    "package_versions",
    "reference",
    "resolve_reference",
    "sha256_file",
    "write_error",
]

#: Distributions whose versions each artifact records.
_TRACKED_PACKAGES = (
    "nidtools",
    "numpy",
    "torch",
    "opencv-python-headless",
    "onnxruntime",
    "onnx",
    "h5py",
    "scipy",
    "scikit-image",
    "trimesh",
)


def reference(target: Path, folder: Path) -> str:
    """How an artifact in ``folder`` records the file ``target`` it refers to: a POSIX
    path relative to ``folder``, so that the two can be moved or opened from anywhere
    together (``../frames.h5``, ``frames.h5``)."""
    rel = os.path.relpath(Path(target).absolute(), Path(folder).absolute())
    return Path(rel).as_posix()


def resolve_reference(folder: Path, *stored: str | None) -> Path | None:
    """The first file that exists of ``stored`` paths, each taken relative to ``folder``
    (what :func:`reference` writes), else as written (an absolute path, or one relative
    to the current folder, as older artifacts stored them); None if none exists."""
    for text in stored:
        if not text:
            continue
        for candidate in (Path(folder) / text, Path(text)):
            if candidate.is_file():
                return candidate
    return None


def check_format(
    path: Path, found_name: object, found_version: Any, expected_name: str, supported: int
) -> int:
    """Refuse a foreign artifact or one newer than this nidtools reads; return its version.

    ``found_version`` is whatever the file held (an int, a numpy integer, a string, None,
    ...), hence ``Any``: a value ``int()`` cannot take is refused below, not by the types.
    """
    if found_name != expected_name:
        what = f"format {found_name!r}" if found_name else "no nidtools format tag"
        raise ArtifactError(f"{path} is not a {expected_name} artifact ({what})")
    try:
        version = int(found_version)
    except (TypeError, ValueError):
        raise ArtifactError(f"{path} has no valid format version ({found_version!r})") from None
    if version > supported:
        raise ArtifactError(
            f"{path} is {expected_name} version {version}, newer than this nidtools reads "
            f"(up to {supported}); upgrade nidtools"
        )
    if version < 1:
        raise ArtifactError(f"{path} has an invalid format version {version}")
    return version


def package_versions() -> dict[str, str]:
    """Installed versions of the packages that shape an artifact's content."""
    out = {}
    for name in _TRACKED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def sha256_file(path: Path, chunk_bytes: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(chunk_bytes):
            digest.update(chunk)
    return digest.hexdigest()


DATASET_MARKERS = ("rgb.txt", "depth.txt", "rgb", "depth", "results")
"""What a dataset folder holds and a run folder does not (TUM and Bonn: rgb.txt,
depth.txt, rgb/, depth/; Replica: results/)."""


def frames_in(path: Path) -> Path:
    """The frames file a FRAMES argument names: the file itself, or a run folder's
    ``frames.h5``; a dataset folder is refused with the command that makes one."""
    if not path.is_dir():
        return path
    if (path / "frames.h5").is_file():
        return path / "frames.h5"
    if any((path / m).exists() for m in DATASET_MARKERS):
        raise ArtifactError(
            f"{path} is a dataset folder, not a frames file: run `nid preprocess {path}` "
            f"first, then `nid slam run/{path.name}/frames.h5`"
        )
    raise ArtifactError(f"{path} is a folder without frames.h5: give a frames.h5 or its folder")
