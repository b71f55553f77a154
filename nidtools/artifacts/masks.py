"""``masks.h5``: the dynamic masks ``nid slam`` used, per frame (``--save-masks``).

Layout (format ``nidtools.masks``, version 1)::

    attrs: format, format_version, nidtools_version, config_yaml, source (frames.h5),
           width, height, num_frames
    frame   (N,)       int64   frame index in frames.h5
    mask    (N, H, W)  uint8   0 static, 1 the segmenter's mask, 2 found only by the
                               motion masks (slam.motion); gzip, one chunk per frame

Written atomically: the file appears complete or not at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nidtools import __version__
from nidtools.artifacts.base import AtomicFile, check_format, write_error
from nidtools.errors import ArtifactError

MASKS_FORMAT = "nidtools.masks"
MASKS_VERSION = 1
MASKS_FILENAME = "masks.h5"
SEGMENTER, MOTION = 1, 2


class MasksWriter:
    """Appends frames' masks; the file appears only on :meth:`commit`."""

    def __init__(self, path: Path, width: int, height: int, attrs: dict[str, Any]):
        self.path = Path(path)
        self._atomic = AtomicFile(self.path)
        self._n = 0
        self._closed = False
        try:
            self._h5 = h5py.File(self._atomic.tmp_path, "w")
            self._h5.create_dataset("frame", (0,), np.int64, maxshape=(None,), chunks=(1024,))
            self._h5.create_dataset(
                "mask",
                (0, height, width),
                np.uint8,
                maxshape=(None, height, width),
                chunks=(1, height, width),
                compression="gzip",
                compression_opts=1,
            )
            root = self._h5.attrs
            root["format"] = MASKS_FORMAT
            root["format_version"] = MASKS_VERSION
            root["nidtools_version"] = __version__
            root["width"], root["height"] = width, height
            for key, value in attrs.items():
                root[key] = value
        except OSError as exc:
            self._atomic.discard()
            raise write_error(self.path, exc) from None

    def append(self, frame_index: int, segmenter: np.ndarray | None, final: np.ndarray | None):
        """One frame: ``segmenter`` its segmenter mask, ``final`` the mask slam used."""
        h, w = self._h5["mask"].shape[1:]
        code = np.zeros((h, w), np.uint8)
        if final is not None:
            code[final] = MOTION
        if segmenter is not None:
            code[segmenter & (final if final is not None else True)] = SEGMENTER
        try:
            for name in ("frame", "mask"):
                self._h5[name].resize(self._n + 1, axis=0)
            self._h5["frame"][self._n] = frame_index
            self._h5["mask"][self._n] = code
        except OSError as exc:
            self.discard()
            raise write_error(self.path, exc) from None
        self._n += 1

    def commit(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._h5.attrs["num_frames"] = self._n
            self._h5.close()
            self._atomic.commit()
        except OSError as exc:
            self._atomic.discard()
            raise write_error(self.path, exc) from None

    def discard(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._h5.close()
        except Exception:
            pass
        self._atomic.discard()


def read_masks(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(frame indices (N,), codes (N, H, W) uint8) of a ``masks.h5``.

    Raises:
        ArtifactError: missing, foreign, newer or unreadable file.
    """
    from nidtools.artifacts.frames import open_h5

    with open_h5(Path(path), "masks artifact") as h5:
        fmt = h5.attrs.get("format")
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        check_format(path, fmt, h5.attrs.get("format_version"), MASKS_FORMAT, MASKS_VERSION)
        try:
            return h5["frame"][:], h5["mask"][:]
        except (KeyError, OSError) as exc:
            raise ArtifactError(f"cannot read {path}: {exc}") from None
