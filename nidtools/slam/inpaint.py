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
from nidtools.slam.keyframes import Keyframe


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


_BLOCK = 8


def _grow_3x3(m: np.ndarray) -> np.ndarray:
    """(H, W) bool ``m`` grown by one cell in each of the 8 directions."""
    g = m.copy()
    g[1:] |= m[:-1]
    g[:-1] |= m[1:]
    g[:, 1:] |= g[:, :-1].copy()
    g[:, :-1] |= g[:, 1:].copy()
    return g


def _candidate_pixels(
    kf: Keyframe, T_cur_kf: np.ndarray, camera: PinholeCamera, box: tuple[int, int, int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of a keyframe's valid pixels that may land in ``box``.

    A coarse pass projects each 8x8 block's centre at the block's nearest and farthest
    valid depth and keeps the blocks where either lands within a margin of the box (and
    their neighbours), so only the blocks facing the dynamic region are projected at
    full resolution. The margin covers a block's own extent, magnified when the
    current view is closer than the keyframe.
    """
    H, W = kf.depth_m.shape
    d_min, d_max = kf.depth_range_per_block(_BLOCK)
    Hb, Wb = d_max.shape
    bv, bu = np.nonzero(d_max > 0)
    if bv.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    z = np.concatenate([d_min[bv, bu], d_max[bv, bu]])
    c = (_BLOCK - 1) / 2
    v0 = np.tile(bv * _BLOCK + c, 2)
    u0 = np.tile(bu * _BLOCK + c, 2)
    q = camera.backproject(u0, v0, z).astype(np.float32) @ T_cur_kf[:3, :3].T + T_cur_kf[:3, 3]
    uq, vq, front = camera.project(q)
    margin = _BLOCK * np.maximum(z / np.maximum(q[:, 2], 0.05), 1.0)
    near = (
        front
        & (vq >= box[0] - margin)
        & (vq <= box[1] + margin)
        & (uq >= box[2] - margin)
        & (uq <= box[3] + margin)
    )
    near = near[: bv.size] | near[bv.size :]
    if not near.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    blocks = np.zeros((Hb, Wb), bool)
    blocks[bv[near], bu[near]] = True
    grown = _grow_3x3(blocks)  # neighbours of a block that lands near may land in
    sel = np.repeat(np.repeat(grown, _BLOCK, 0), _BLOCK, 1)[:H, :W]
    v, u = np.nonzero(sel & (kf.depth_m > 0))
    return v, u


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
    zbuf = np.full(H * W, np.inf, dtype=np.float32)
    cbuf = np.zeros((H * W, 3), dtype=np.uint8)
    target = mask.reshape(-1)
    T_cam_world = np.linalg.inv(T_world_cam)
    ys, xs = np.nonzero(mask)
    box = (ys.min() - 1, ys.max() + 1, xs.min() - 1, xs.max() + 1)  # the mask's bounding box
    grown = _grow_3x3(np.pad(mask, 1))  # the mask grown by one pixel, with a 1-pixel border
    for k in order_by_proximity(T_world_cam, keyframes)[:max_keyframes]:
        kf = keyframes[k]
        T = (T_cam_world @ kf.T_world_cam).astype(np.float32)  # keyframe camera -> this one
        v, u = _candidate_pixels(kf, T, camera, box)
        if v.size == 0:
            continue
        z = kf.depth_m[v, u]
        q = camera.backproject(u, v, z).astype(np.float32) @ T[:3, :3].T + T[:3, 3]
        uq, vq, front = camera.project(q)
        uq, vq, zq = uq[front], vq[front], q[front, 2]
        ur, vr = np.floor(uq + 0.5).astype(np.int64), np.floor(vq + 0.5).astype(np.int64)
        # Every pixel a point may fill lies within one pixel of its nearest pixel, so
        # points whose nearest pixel is off the grown mask can go now.
        keep = (ur >= -1) & (ur <= W) & (vr >= -1) & (vr <= H)
        keep[keep] = grown[vr[keep] + 1, ur[keep] + 1]
        if not keep.any():
            continue
        uq, vq, zk, ur, vr = uq[keep], vq[keep], zq[keep], ur[keep], vr[keep]
        colk = kf.color_rgb[v[front][keep], u[front][keep]]
        # The pixel each point falls in, and the 2x2 pixels around its projection as a
        # second choice (they close the pinholes; a direct hit is exact, so it wins).
        u0, v0 = np.floor(uq).astype(np.int64), np.floor(vq).astype(np.int64)
        pu = np.concatenate([ur, u0, u0 + 1, u0, u0 + 1])
        pv = np.concatenate([vr, v0, v0, v0 + 1, v0 + 1])
        prio = np.repeat(np.array([0, 1, 1, 1, 1], np.int8), len(uq))
        pz = np.tile(zk, 5)
        pc = np.tile(colk, (5, 1))
        inside = (pu >= 0) & (pu < W) & (pv >= 0) & (pv < H)
        pix = pv[inside] * W + pu[inside]
        pz, pc, prio = pz[inside], pc[inside], prio[inside]
        on_mask = target[pix]
        pix, pz, pc, prio = pix[on_mask], pz[on_mask], pc[on_mask], prio[on_mask]
        if pix.size == 0:
            continue
        # z-buffer within this keyframe: per pixel, direct hits first, then the nearest.
        # One key orders both (depths are far below 1 km); a scatter-min beats a sort.
        key = pz.astype(np.float64) + 1e3 * prio
        best = np.full(H * W, np.inf)
        np.minimum.at(best, pix, key)
        win = key == best[pix]
        pix, pz, pc = pix[win], pz[win], pc[win]
        # Across keyframes: fill empty pixels; replace only with a clearly nearer surface.
        take = np.isinf(zbuf[pix]) | (pz < zbuf[pix] - occlusion_margin_m)
        zbuf[pix[take]] = pz[take]
        cbuf[pix[take]] = pc[take]
    got = np.isfinite(zbuf) & target
    filled = got.reshape(H, W)
    depth.reshape(-1)[got] = zbuf[got]
    color.reshape(-1, 3)[got] = cbuf[got]
    return InpaintResult(color, depth, filled, n_masked)
