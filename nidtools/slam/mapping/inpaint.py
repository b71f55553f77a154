"""Background inpainting (paper, Method A): fill the dynamic region from earlier keyframes.

After a frame is tracked, the static pixels of stored keyframes (their colour,
depth and estimated poses) are projected into it, nearest keyframes first, and
fill the pixels under its dynamic mask:

* within one keyframe, a z-buffer keeps the nearest point per pixel, so surfaces
  the keyframe saw behind others do not bleed through;
* a later (farther) keyframe fills what the earlier ones left empty, and replaces
  a filled pixel only with a surface clearly in front of it (by
  ``occlusion_margin_m``), so an occluder seen only from farther away still wins;
* each point fills the pixel it falls in and, as a second choice, the 2x2 pixels
  around its projection, which closes the pinholes a forward projection leaves when
  the keyframe saw the surface from farther away or more obliquely.

Pixels no keyframe saw stay empty and are counted. Shapes: images (H, W), poses
(4, 4) camera-to-world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.geometry import so3_log
from nidtools.jit import njit
from nidtools.slam.graph.keyframes import Keyframe


@dataclass
class InpaintResult:
    """The repaired frame.

    Attributes:
        color_rgb: (H, W, 3) uint8, masked pixels filled where possible.
        depth_m: (H, W) float32, masked pixels filled where possible (0 elsewhere there).
        filled: (H, W) bool, the masked pixels that got a value.
        masked: number of pixels under the dynamic mask.
    """

    color_rgb: np.ndarray
    depth_m: np.ndarray
    filled: np.ndarray
    masked: int

    @property
    def filled_share(self) -> float:
        return float(self.filled.sum()) / self.masked if self.masked else 1.0


def order_by_proximity(
    T_world_cam: np.ndarray, keyframes: list[Keyframe], metres_per_radian: float = 0.5
) -> list[int]:
    """Keyframe indices sorted by pose distance (translation + weighted rotation angle)."""

    def distance(kf: Keyframe) -> float:
        dt = np.linalg.norm(kf.T_world_cam[:3, 3] - T_world_cam[:3, 3])
        dr = np.linalg.norm(so3_log(kf.T_world_cam[:3, :3].T @ T_world_cam[:3, :3]))
        return float(dt + metres_per_radian * dr)

    return sorted(range(len(keyframes)), key=lambda i: distance(keyframes[i]))


@njit
def _splat_keyframe(
    depth_kf: np.ndarray,
    color_kf: np.ndarray,
    T_cur_kf: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    mask: np.ndarray,
    box: tuple[int, int, int, int],
    best_key: np.ndarray,
    best_z: np.ndarray,
    best_c: np.ndarray,
) -> None:
    """One keyframe's z-buffer over the masked pixels of the current frame.

    Each valid keyframe pixel (``depth_kf`` (H, W) metres, ``color_kf`` (H, W, 3)) is
    moved into the current camera by ``T_cur_kf`` (4, 4) and offered to the pixel it
    falls in and, as a second choice, to the 2x2 pixels around its projection; a
    masked pixel (``mask`` (H, W) bool, within ``box``: its first and last rows and
    columns) keeps the direct hit before any second choice,
    then the nearest surface. ``best_key`` (H*W, float64, inf = none yet) holds that
    order (depth + 1 km for a second choice), ``best_z`` (float32) and ``best_c``
    (H*W, 3) its depth and colour; all three are read and written at masked pixels only.
    """
    fx, fy, cx, cy = intrinsics
    H, W = mask.shape
    T = T_cur_kf
    # Every pixel a point offers itself to is floor(its projection) or the next one.
    v_lo, v_hi, u_lo, u_hi = box[0] - 1.0, box[1] + 1.0, box[2] - 1.0, box[3] + 1.0
    for v in range(depth_kf.shape[0]):
        ry = (v - cy) / fy
        # Each row's rotated ray direction without its column part, then per column.
        ax, ay, az = T[0, 1] * ry + T[0, 2], T[1, 1] * ry + T[1, 2], T[2, 1] * ry + T[2, 2]
        for u in range(depth_kf.shape[1]):
            z = np.float64(depth_kf[v, u])
            if z <= 0:
                continue
            rx = (u - cx) / fx
            qz = (T[2, 0] * rx + az) * z + T[2, 3]
            if qz <= 0.05:
                continue
            iz = 1.0 / qz
            uq = fx * ((T[0, 0] * rx + ax) * z + T[0, 3]) * iz + cx
            if not u_lo <= uq < u_hi:
                continue
            vq = fy * ((T[1, 0] * rx + ay) * z + T[1, 3]) * iz + cy
            if not v_lo <= vq < v_hi:
                continue
            u0, v0 = int(np.floor(uq)), int(np.floor(vq))
            ur, vr = int(np.floor(uq + 0.5)), int(np.floor(vq + 0.5))
            for c in range(5):
                if c == 0:
                    pu, pv, key = ur, vr, qz
                else:
                    pu, pv, key = u0 + (c - 1) % 2, v0 + (c - 1) // 2, qz + 1e3
                if pu < 0 or pu >= W or pv < 0 or pv >= H or not mask[pv, pu]:
                    continue
                pix = pv * W + pu
                if key < best_key[pix]:
                    best_key[pix] = key
                    best_z[pix] = np.float32(qz)
                    best_c[pix, 0] = color_kf[v, u, 0]
                    best_c[pix, 1] = color_kf[v, u, 1]
                    best_c[pix, 2] = color_kf[v, u, 2]


@njit
def _merge(
    masked_pix: np.ndarray,
    best_key: np.ndarray,
    best_z: np.ndarray,
    best_c: np.ndarray,
    zbuf: np.ndarray,
    cbuf: np.ndarray,
    occlusion_margin_m: float,
) -> None:
    """Merge one keyframe's z-buffer into the frame's (``zbuf``, ``cbuf``) at the masked
    pixels (flat indices): fill empty pixels, replace only with a clearly nearer
    surface; then clear the keyframe's buffer for the next one."""
    for pix in masked_pix:
        if not np.isfinite(best_key[pix]):
            continue
        z = best_z[pix]
        if not np.isfinite(zbuf[pix]) or z < zbuf[pix] - occlusion_margin_m:
            zbuf[pix] = z
            for c in range(3):
                cbuf[pix, c] = best_c[pix, c]
        best_key[pix] = np.inf


def inpaint(
    color_rgb: np.ndarray,
    depth_m: np.ndarray,
    mask: np.ndarray,
    T_world_cam: np.ndarray,
    camera: PinholeCamera,
    keyframes: list[Keyframe],
    max_keyframes: int = 5,
    occlusion_margin_m: float = 0.05,
) -> InpaintResult:
    """Fill the masked pixels of one frame from keyframes (see the module docstring).

    Args:
        color_rgb: (H, W, 3) uint8 colour of the frame.
        depth_m: (H, W) float32 its depth (dynamic pixels may hold anything; they are replaced).
        mask: (H, W) bool dynamic mask (True = to fill).
        T_world_cam: (4, 4) the frame's tracked pose.
        keyframes: candidates; each uses its static pixels only (depth > 0).
        max_keyframes: how many of the nearest keyframes to project.
    """
    H, W = mask.shape
    color = color_rgb.copy()
    depth = np.where(mask, np.float32(0), depth_m).astype(np.float32)
    n_masked = int(mask.sum())
    filled = np.zeros((H, W), dtype=bool)
    if n_masked == 0 or not keyframes:
        return InpaintResult(color, depth, filled, n_masked)
    masked_pix = np.flatnonzero(mask)
    rows, cols = np.divmod(masked_pix, W)
    box = (int(rows[0]), int(rows[-1]), int(cols.min()), int(cols.max()))
    # Per-pixel buffers, read and written at masked pixels only: left uninitialised
    # elsewhere, their untouched pages are never faulted in (a few ms a frame at 640x480).
    zbuf = np.empty(H * W, dtype=np.float32)  # the frame's: nearest accepted surface
    cbuf = np.empty((H * W, 3), dtype=np.uint8)
    best_key = np.empty(H * W)  # one keyframe's z-buffer, cleared by _merge
    best_z = np.empty(H * W, dtype=np.float32)
    best_c = np.empty((H * W, 3), dtype=np.uint8)
    zbuf[masked_pix] = np.inf
    best_key[masked_pix] = np.inf
    T_cam_world = np.linalg.inv(T_world_cam)
    intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy)
    for k in order_by_proximity(T_world_cam, keyframes)[:max_keyframes]:
        kf = keyframes[k]
        T_cur_kf = T_cam_world @ kf.T_world_cam
        _splat_keyframe(
            kf.depth_m, kf.color_rgb, T_cur_kf, intrinsics, mask, box, best_key, best_z, best_c
        )
        _merge(masked_pix, best_key, best_z, best_c, zbuf, cbuf, occlusion_margin_m)
    got = masked_pix[np.isfinite(zbuf[masked_pix])]
    filled.reshape(-1)[got] = True
    depth.reshape(-1)[got] = zbuf[got]
    color.reshape(-1, 3)[got] = cbuf[got]
    return InpaintResult(color, depth, filled, n_masked)
