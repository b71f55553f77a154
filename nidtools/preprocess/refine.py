"""Depth-guided refinement of a dynamic mask's edges (paper, Method A).

For each boundary pixel ``b`` of the mask, take the square window of half-size
``r`` around it and the range ``[lo(b), hi(b)]`` of the valid depth of the mask's
pixels in that window; every outside-mask pixel of the window whose depth lies in
that range joins the mask. One pass, so a mask grows by at most ``r`` pixels.

Our addition: a connected part of the mask is refined only if at least
``min_valid_share`` of its pixels have valid depth. When the sensor returned no
depth for most of an object (too close, dark clothes), the few valid depths under
its mask belong to the background the mask overlaps at its edges, and following
them would grow the mask into the background. On TUM fr3/walking_xyz (people
within 0.5 m have no depth) this keeps refinement from lowering the mask's IoU.

Vectorised in two steps: ``lo``/``hi`` are exact min/max filters (OpenCV erode /
dilate with a square kernel), and the membership test gathers every (boundary
pixel, window offset) pair at once instead of looping over pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from nidtools.geometry import check_shape

_NONE_LO = np.float32(1e30)
_MAX_PAIRS = 4_000_000  # bound memory of one gather (~100 MB)


def mask_boundary(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: mask pixels with at least one 8-neighbour outside the mask.

    Pixels beyond the image border do not count as outside.
    """
    m = mask.astype(np.uint8)
    eroded = cv2.erode(m, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    return mask & (eroded == 0)


def refine_mask(
    mask: np.ndarray, depth_m: np.ndarray, radius_px: int = 5, min_valid_share: float = 0.5
) -> np.ndarray:
    """Grow a dynamic mask into adjacent pixels of the same depth range.

    Args:
        mask: (H, W) bool, True = dynamic.
        depth_m: (H, W) float32 metres, 0 = invalid (the revised depth).
        radius_px: half-size ``r`` of the (2r+1) x (2r+1) window.
        min_valid_share: connected mask parts with a smaller share of valid depth
            are left as they are (0 refines every part, as the paper states it).

    Returns:
        (H, W) bool refined mask, a superset of ``mask``.
    """
    check_shape(mask, (None, None), "mask")
    check_shape(depth_m, mask.shape, "depth_m")
    mask = mask.astype(bool)
    if radius_px <= 0 or not mask.any():
        return mask.copy()
    H, W = mask.shape
    depth = np.asarray(depth_m, dtype=np.float32)
    valid = depth > 0
    n_parts, found = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    labels = np.asarray(found, dtype=np.int32)
    share = np.bincount(labels[valid], minlength=n_parts) / np.maximum(
        np.bincount(labels.ravel(), minlength=n_parts), 1
    )
    trusted_part = share >= min_valid_share
    trusted_part[0] = False  # label 0 is the outside
    trusted = trusted_part[labels]
    inside = trusted & valid
    kernel = np.ones((2 * radius_px + 1, 2 * radius_px + 1), np.uint8)
    lo = cv2.erode(
        np.where(inside, depth, _NONE_LO),
        kernel,
        borderType=cv2.BORDER_CONSTANT,
        borderValue=float(_NONE_LO),
    )
    hi = cv2.dilate(
        np.where(inside, depth, np.float32(0)),
        kernel,
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0.0,
    )
    # Boundary pixels of trusted parts whose window holds some valid mask depth.
    by, bx = np.nonzero(mask_boundary(mask) & trusted & (hi > 0))
    out = mask.copy()
    if by.size == 0:
        return out
    offsets = np.arange(-radius_px, radius_px + 1)
    dy, dx = (g.ravel() for g in np.meshgrid(offsets, offsets, indexing="ij"))
    step = max(1, _MAX_PAIRS // dy.size)
    addable = valid & ~mask
    for s in range(0, by.size, step):
        b_y, b_x = by[s : s + step, None], bx[s : s + step, None]
        y, x = b_y + dy, b_x + dx  # (B, (2r+1)^2) window pixels of each boundary pixel
        inb = (y >= 0) & (y < H) & (x >= 0) & (x < W)
        y, x = np.where(inb, y, 0), np.where(inb, x, 0)
        d = depth[y, x]
        hit = inb & addable[y, x] & (d >= lo[b_y, b_x]) & (d <= hi[b_y, b_x])
        out[y[hit], x[hit]] = True
    return out
