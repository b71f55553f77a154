"""Reading colour, depth and mask images, with one clear error for each way they fail."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from nidtools.errors import DatasetError

# OpenCV prints libpng/libjpeg complaints to stderr before returning None; the
# error we raise says the same thing once, with the file name.
cv2.setLogLevel(0) if hasattr(cv2, "setLogLevel") else None


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"  # the last chunk's type and CRC: every PNG ends so


def _is_truncated_png(buf: np.ndarray) -> bool:
    return bytes(buf[:8]) == _PNG_SIGNATURE and bytes(buf[-8:]) != _PNG_IEND


def _imread(path: Path, flags: int, what: str) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(f"{what} {path} does not exist")
    try:
        buf = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise DatasetError(f"cannot read {what} {path}: {exc.strerror}") from None
    if _is_truncated_png(buf):
        # Caught before decoding: libpng would print its own line to stderr first.
        raise DatasetError(f"{what} {path} is a truncated PNG (an interrupted copy?)")
    image = cv2.imdecode(buf, flags) if buf.size else None
    if image is None:
        raise DatasetError(f"{what} {path} is not a readable image (truncated or corrupt?)")
    return image


def read_color(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a PNG or JPEG (grey images are expanded to RGB)."""
    image = _imread(Path(path), cv2.IMREAD_UNCHANGED, "colour image")
    if image.dtype != np.uint8:
        raise DatasetError(f"colour image {path} is {image.dtype}, expected 8-bit")
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth(path: Path, depth_scale: float) -> np.ndarray:
    """(H, W) float32 metres from a single-channel 16-bit PNG (0 stays 0 = invalid).

    Args:
        depth_scale: PNG units per metre (TUM 5000, Replica 6553.5).
    """
    image = _imread(Path(path), cv2.IMREAD_UNCHANGED, "depth image")
    if image.ndim != 2 or image.dtype != np.uint16:
        kind = f"{image.shape[2]}-channel " if image.ndim == 3 else ""
        raise DatasetError(
            f"depth image {path} is {kind}{image.dtype}; expected a single-channel 16-bit PNG"
        )
    return image.astype(np.float32) * np.float32(1.0 / depth_scale)


def read_mask(path: Path) -> np.ndarray:
    """(H, W) integer image of a mask PNG, values as stored (multi-channel: first channel)."""
    image = _imread(Path(path), cv2.IMREAD_UNCHANGED, "mask image")
    return image[:, :, 0] if image.ndim == 3 else image
