"""Image pyramids for dense alignment: per level the depth, intensity and its gradients,
the back-projected vertices and their normals, at half the resolution of the level
before (:func:`build_pyramid`).

Shapes: images are (H, W); vertices and normals (H, W, 3) in metres, camera frame
(OpenCV axes); depth in metres, 0 = invalid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.jit import njit


@dataclass
class Level:
    """One pyramid level of an RGB-D view.

    Attributes:
        depth_m: (H, W) float32, 0 = invalid or excluded (e.g. dynamic pixels).
        gray: (H, W) float32 intensity in [0, 1].
        grad_x, grad_y: (H, W) float32 intensity gradients per pixel.
        vertex: (H, W, 3) float32 back-projected points, camera frame.
        normal: (H, W, 3) float32 unit normals facing the camera (0 where unknown).
        fx, fy, cx, cy: intrinsics of this level.
        dynamic: (H, W) bool pixels of moving objects (their depth is already 0; this
            also keeps them out of the photometric term), or None.
    """

    depth_m: np.ndarray
    gray: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    vertex: np.ndarray
    normal: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    dynamic: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth_m.shape


def _vertex_map(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    H, W = depth.shape
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    x = (u - cx) / fx * depth
    y = (v - cy) / fy * depth
    return np.stack([x, y, depth], axis=-1).astype(np.float32)


@njit
def _normal_map(vertex: np.ndarray, depth: np.ndarray, max_jump_m: float = 0.1) -> np.ndarray:
    """(H, W, 3) float32 unit normals from central differences of the (H, W, 3) vertex
    map, facing the camera (``n . v < 0``); 0 on the border, where a neighbour's depth is
    missing, and across depth jumps of ``max_jump_m`` or more."""
    H, W = depth.shape
    n = np.zeros((H, W, 3), dtype=np.float32)
    for i in range(1, H - 1):
        for j in range(1, W - 1):
            dl, dr, du, dd = depth[i, j - 1], depth[i, j + 1], depth[i - 1, j], depth[i + 1, j]
            if not (dl > 0 and dr > 0 and du > 0 and dd > 0 and depth[i, j] > 0):
                continue
            if abs(dr - dl) >= max_jump_m or abs(dd - du) >= max_jump_m:
                continue
            ax = vertex[i, j + 1, 0] - vertex[i, j - 1, 0]
            ay = vertex[i, j + 1, 1] - vertex[i, j - 1, 1]
            az = vertex[i, j + 1, 2] - vertex[i, j - 1, 2]
            bx = vertex[i + 1, j, 0] - vertex[i - 1, j, 0]
            by = vertex[i + 1, j, 1] - vertex[i - 1, j, 1]
            bz = vertex[i + 1, j, 2] - vertex[i - 1, j, 2]
            cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            norm = np.sqrt(cx * cx + cy * cy + cz * cz)
            if norm <= 1e-12:
                continue
            cx, cy, cz = cx / norm, cy / norm, cz / norm
            if cx * vertex[i, j, 0] + cy * vertex[i, j, 1] + cz * vertex[i, j, 2] > 0:
                cx, cy, cz = -cx, -cy, -cz
            n[i, j, 0], n[i, j, 1], n[i, j, 2] = cx, cy, cz
    return n


@njit
def _downsample_depth(depth: np.ndarray) -> np.ndarray:
    """Halve a depth image: mean of the valid values of each 2x2 block, if they agree
    within 5 cm (else the nearest), so no value is invented across an edge."""
    H, W = depth.shape
    out = np.zeros((H // 2, W // 2), dtype=np.float32)
    for i in range(H // 2):
        for j in range(W // 2):
            n = 0
            total = np.float32(0.0)
            big, small = -np.inf, np.inf
            for di in range(2):
                for dj in range(2):
                    d = depth[2 * i + di, 2 * j + dj]
                    if d > 0:
                        n += 1
                        total += d
                        big, small = max(big, d), min(small, d)
            if n > 0:
                out[i, j] = total / n if big - small < 0.05 else small
    return out


def halve_mask(mask: np.ndarray) -> np.ndarray:
    """A (H, W) mask (bool or 0/1) at (H // 2, W // 2): a pixel is set if any of the
    four it covers is (an odd last row or column is cut, as the depth's halving does)."""
    h, w = mask.shape[0] // 2, mask.shape[1] // 2
    m = mask[: 2 * h, : 2 * w]
    return m[0::2, 0::2] | m[1::2, 0::2] | m[0::2, 1::2] | m[1::2, 1::2]


def make_level(
    depth_m: np.ndarray,
    gray: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    grads: tuple[np.ndarray, np.ndarray] | None = None,
) -> Level:
    """A pyramid level from depth (0 = invalid) and gray intensity at the same size
    (``grads``: its (grad_x, grad_y) when already at hand)."""
    if grads is None:
        grads = (
            cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8),
            cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8),
        )
    vertex = _vertex_map(depth_m, fx, fy, cx, cy)
    gx, gy = grads
    return Level(depth_m, gray, gx, gy, vertex, _normal_map(vertex, depth_m), fx, fy, cx, cy)


def build_pyramid(
    color_rgb: np.ndarray,
    depth_m: np.ndarray,
    camera: PinholeCamera,
    levels: int,
    first_level: int = 1,
    dynamic: np.ndarray | None = None,
    same_color: list[Level] | None = None,
) -> list[Level]:
    """Pyramid, finest first, starting at ``first_level`` halvings of the full image.

    Args:
        color_rgb: (H, W, 3) uint8. depth_m: (H, W) float32 metres, 0 = invalid (set
            excluded pixels, e.g. dynamic ones, to 0 before).
        levels: number of levels returned.
        dynamic: (H, W) bool mask of moving objects, or None.
        same_color: a pyramid of the same levels of this ``color_rgb`` (the frame under
            another mask): its intensities and gradients are taken, not recomputed.
    """
    if same_color is not None and len(same_color) != levels:
        raise ValueError(f"same_color has {len(same_color)} levels, not {levels}")
    gray: np.ndarray | None = None
    if same_color is None:
        gray = cv2.cvtColor(color_rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    depth: np.ndarray = depth_m.astype(np.float32)
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    dyn: np.ndarray | None = (
        None if dynamic is None or not dynamic.any() else dynamic.astype(np.uint8)
    )
    out = []
    for k in range(first_level + levels):
        if k >= first_level:
            if same_color is None:
                assert gray is not None
                level = make_level(depth, gray, fx, fy, cx, cy)
            else:
                old = same_color[k - first_level]
                level = make_level(depth, old.gray, fx, fy, cx, cy, (old.grad_x, old.grad_y))
            level.dynamic = None if dyn is None else dyn.astype(bool)
            out.append(level)
        if k == first_level + levels - 1:
            break
        depth = _downsample_depth(depth)
        if dyn is not None:
            dyn = halve_mask(dyn)
        if gray is not None:
            gray = cv2.resize(gray, (depth.shape[1], depth.shape[0]), interpolation=cv2.INTER_AREA)
        fx, fy = fx / 2, fy / 2
        cx, cy = (cx + 0.5) / 2 - 0.5, (cy + 0.5) / 2 - 0.5
    return out
