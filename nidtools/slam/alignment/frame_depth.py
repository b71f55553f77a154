"""A frame's depth as slam uses it: measured (non-finite and negative values 0) and with
a dynamic mask's pixels 0, in one compiled pass or numpy's (the same arrays)."""

from __future__ import annotations

import numpy as np

from nidtools.artifacts.frames import PreprocessedFrame
from nidtools.jit import njit


def measured_depth(frame: PreprocessedFrame) -> np.ndarray:
    """(H, W) float32 revised depth, every pixel, with non-finite and negative values 0."""
    return measured_and_masked(kernel_dtype(frame.depth_m), NO_MASK)[0]


NO_MASK = np.zeros((0, 0), dtype=bool)


def kernel_dtype(depth_m: np.ndarray) -> np.ndarray:
    """``depth_m`` as float32 or float64 (the compiled loop's; other dtypes convert
    exactly to float64)."""
    if depth_m.dtype in (np.float32, np.float64):
        return depth_m
    return depth_m.astype(np.float64)


@njit
def measured_and_masked(depth_m: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (H, W) float32 measured depth (non-finite values 0, then negative ones: a
    float64 too large for float32 stays inf, as numpy's cast makes it) and the same with
    ``mask``'s pixels 0 (``mask`` (H, W) bool, or (0, 0) for none: then the same array)."""
    H, W = depth_m.shape
    measured = np.empty((H, W), np.float32)
    masked = mask.shape[0] > 0
    depth = np.empty((H, W), np.float32) if masked else measured
    for v in range(H):
        for u in range(W):
            x = depth_m[v, u]
            y = np.float32(x) if np.isfinite(x) else np.float32(0.0)
            if y < 0:
                y = np.float32(0.0)
            measured[v, u] = y
            if masked:
                depth[v, u] = np.float32(0.0) if mask[v, u] else y
    return measured, depth


def measured_and_masked_numpy(
    depth_m: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`measured_and_masked` in numpy's whole-array passes (``mask`` (H, W))."""
    with np.errstate(over="ignore"):  # a float64 too large for float32: inf, as the loop's
        measured = np.where(np.isfinite(depth_m), depth_m, 0).astype(np.float32)
    measured[measured < 0] = 0
    return measured, np.where(mask, np.float32(0), measured)


def static_depth(depth_m: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """(H, W) float32: ``depth_m`` measured, ``mask``'s pixels 0 (None: none), in numpy
    (no compiled loop to load: for the few frames a checkpoint's keyframes are)."""
    measured, masked = measured_and_masked_numpy(
        kernel_dtype(depth_m), np.zeros(depth_m.shape, bool) if mask is None else mask
    )
    return measured if mask is None else masked
