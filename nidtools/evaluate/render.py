"""Depth images of a triangle mesh seen by a pinhole camera: a numpy z-buffer rasteriser.

Used for the Depth L1 metric. Chosen over ray casting: trimesh's ray
casting needs ``rtree`` or Embree (neither is a dependency here), and a plain numpy
ray-triangle test costs rays x triangles. Rasterising costs about the number of
pixels each triangle covers: the 50k-face Replica office0 mesh renders at 1200x680 in
about 0.2 s on one core (``bench/bench_evaluate.py --mesh``).

Conventions (:mod:`nidtools.geometry`): ``T_world_cam`` camera-to-world, OpenCV axes
(z forward), pixel centres at integer ``(u, v)``; depth is z along the optical axis in
metres, 0 where no surface is seen. Triangles are drawn from both sides (meshes from
marching cubes do not have consistent winding); the parts of triangles in front of
the near plane are kept by clipping them against it; a pixel takes the depth,
interpolated perspective-correctly (``1/z`` is linear on the image), of the nearest
triangle whose closed interior contains its centre.
"""

from __future__ import annotations

import numpy as np

from nidtools.geometry import check_shape

#: Candidate (triangle, pixel) samples processed at once; bounds the memory (~100 MB).
_CHUNK = 1 << 20


def _clip_near(tri: np.ndarray, near: float) -> np.ndarray:
    """Clip (F, 3, 3) camera-frame triangles to ``z >= near``; returns (F', 3, 3)."""
    front = tri[:, :, 2] > near
    n_front = front.sum(axis=1)
    out = [tri[n_front == 3]]
    for count in (1, 2):
        sel = tri[n_front == count]
        if not len(sel):
            continue
        f = front[n_front == count]
        # The odd vertex: the single front one (count 1) or the single behind one (2).
        odd = np.argmax(f if count == 1 else ~f, axis=1)
        order = (odd[:, None] + np.arange(3)[None, :]) % 3  # keeps the winding
        t = np.take_along_axis(sel, order[:, :, None], axis=1)
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        ab = a + ((near - a[:, 2]) / (b[:, 2] - a[:, 2]))[:, None] * (b - a)
        ac = a + ((near - a[:, 2]) / (c[:, 2] - a[:, 2]))[:, None] * (c - a)
        if count == 1:
            out.append(np.stack([a, ab, ac], axis=1))
        else:
            out.append(np.stack([ab, b, c], axis=1))
            out.append(np.stack([ab, c, ac], axis=1))
    return np.concatenate(out, axis=0)


def render_depth(
    vertices_world: np.ndarray,
    faces: np.ndarray,
    T_world_cam: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    near_m: float = 1e-3,
) -> np.ndarray:
    """Render the depth of a mesh from one camera.

    Args:
        vertices_world: (V, 3) float vertices, world frame, metres.
        faces: (F, 3) int vertex indices.
        T_world_cam: (4, 4) camera-to-world pose.
        K: (3, 3) pinhole intrinsics (no distortion).
        width, height: image size in pixels.
        near_m: near plane; geometry closer than it is clipped away (must be > 0).

    Returns:
        (height, width) float32 depth in metres, 0 where no surface.
    """
    check_shape(vertices_world, (None, 3), "vertices_world")
    check_shape(faces, (None, 3), "faces")
    check_shape(T_world_cam, (4, 4), "T_world_cam")
    check_shape(K, (3, 3), "K")
    if not near_m > 0:
        raise ValueError(f"near_m must be positive, got {near_m}")
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    cam = (np.asarray(vertices_world, dtype=np.float64) - t) @ R  # R^T (p - t), row-wise
    tri = cam[np.asarray(faces, dtype=np.int64)]
    tri = tri[(tri[:, :, 2] > near_m).any(axis=1)]
    tri = _clip_near(tri, near_m)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    z = tri[:, :, 2]
    u = fx * tri[:, :, 0] / z + cx
    v = fy * tri[:, :, 1] / z + cy
    u_lo = np.clip(np.ceil(u.min(axis=1)), 0, width)
    u_hi = np.clip(np.floor(u.max(axis=1)), -1, width - 1)
    v_lo = np.clip(np.ceil(v.min(axis=1)), 0, height)
    v_hi = np.clip(np.floor(v.max(axis=1)), -1, height - 1)
    d1u, d1v = u[:, 1] - u[:, 0], v[:, 1] - v[:, 0]
    d2u, d2v = u[:, 2] - u[:, 0], v[:, 2] - v[:, 0]
    area = d1u * d2v - d2u * d1v
    keep = (u_lo <= u_hi) & (v_lo <= v_hi) & (np.abs(area) > 1e-12)
    zbuf = np.full(height * width, np.inf)
    if not keep.any():
        return np.zeros((height, width), dtype=np.float32)
    u0, v0 = u[keep, 0], v[keep, 0]
    inv_area = 1.0 / area[keep]
    iz0 = 1.0 / z[keep, 0]
    diz1, diz2 = 1.0 / z[keep, 1] - iz0, 1.0 / z[keep, 2] - iz0
    d1u, d1v, d2u, d2v = d1u[keep], d1v[keep], d2u[keep], d2v[keep]
    ul, vl = u_lo[keep].astype(np.int64), v_lo[keep].astype(np.int64)
    bw = u_hi[keep].astype(np.int64) - ul + 1
    counts = bw * (v_hi[keep].astype(np.int64) - vl + 1)
    ends = np.cumsum(counts)
    starts = ends - counts
    first = 0
    while first < len(counts):  # chunks of triangles with about _CHUNK pixels in all
        last = max(int(np.searchsorted(ends, starts[first] + _CHUNK, side="right")), first + 1)
        sl = slice(first, last)
        n = counts[sl]
        k = np.repeat(np.arange(first, last), n)
        local = np.arange(int(n.sum())) - np.repeat(starts[sl] - starts[first], n)
        px = ul[k] + local % bw[k]
        py = vl[k] + local // bw[k]
        qu, qv = px - u0[k], py - v0[k]
        w1 = (qu * d2v[k] - qv * d2u[k]) * inv_area[k]
        w2 = (d1u[k] * qv - d1v[k] * qu) * inv_area[k]
        inside = (w1 >= -1e-9) & (w2 >= -1e-9) & (w1 + w2 <= 1 + 1e-9)
        inv_z = iz0[k] + w1 * diz1[k] + w2 * diz2[k]
        inside &= inv_z > 0
        np.minimum.at(zbuf, (py * width + px)[inside], 1.0 / inv_z[inside])
        first = last
    zbuf[~np.isfinite(zbuf)] = 0.0
    return zbuf.reshape(height, width).astype(np.float32)
