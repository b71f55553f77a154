"""Dense feature grids read by trilinear interpolation, with a fused gather.

A grid covers the axis-aligned box ``origin + [0, dims * voxel]`` (world metres) with
``dims + 1`` vertices per axis, each holding a feature vector. Features live in a
flat table ``(V, C)`` so that one :func:`torch.nn.functional.embedding_bag` call
(8 corners, trilinear weights as per-sample weights, mode ``sum``) interpolates all
points at once; its backward scatters into the table and into the weights, so
gradients reach both the features (mapping) and the point positions (tracking,
keyframe poses). Grids of the same voxel size share corner indices: their tables
are concatenated along C and read by a single gather (the geometry and colour
grids of the fine level).

Growing: :meth:`FeatureGrid.grown` returns a larger grid with the old features
copied in place, so the map can extend when the camera sees past it.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from nidtools.jit import njit

# Corner offsets (dx, dy, dz) of a voxel, in the order the weights use.
_OFFSETS = torch.tensor(
    [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=torch.long
)


class FeatureGrid(torch.nn.Module):
    """A dense grid of C-dimensional features over an axis-aligned box.

    Attributes:
        origin: (3,) float64 world position of vertex (0, 0, 0), metres.
        voxel_m: edge length of a voxel, metres.
        dims: (nx, ny, nz) voxels per axis (vertices: dims + 1).
        table: (V, C) parameter, V = prod(dims + 1), x fastest.
    """

    def __init__(
        self,
        origin: np.ndarray,
        voxel_m: float,
        dims: tuple[int, int, int],
        channels: int,
        init_std: float = 0.01,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        self.origin = np.asarray(origin, dtype=np.float64)
        self.voxel_m = float(voxel_m)
        nx, ny, nz = (int(d) for d in dims)
        self.dims = (nx, ny, nz)
        self.channels = int(channels)
        n_vert = math.prod(d + 1 for d in self.dims)
        self.table = torch.nn.Parameter(
            torch.randn(n_vert, channels, generator=generator) * init_std
        )

    @property
    def vertex_dims(self) -> tuple[int, int, int]:
        nx, ny, nz = self.dims
        return nx + 1, ny + 1, nz + 1

    @property
    def extent_m(self) -> np.ndarray:
        return np.asarray(self.dims, dtype=np.float64) * self.voxel_m

    def contains(self, points: torch.Tensor) -> torch.Tensor:
        """(...) bool: points (..., 3) world inside the grid's box (its faces included).

        float32 points take one compiled pass (:func:`_inside_box`, the same float32
        comparisons): a mapping step's 32,000 samples in 0.17-0.18 ms, against 0.60 ms as
        six tensor passes (median of 40 steps on fr1/rpy first 200 and from 600, the
        synthetic loop and hand-held room, 2026-12-22)."""
        lo = torch.as_tensor(self.origin, dtype=points.dtype)
        hi = lo + torch.as_tensor(self.extent_m, dtype=points.dtype)
        if points.dtype == torch.float32:
            flat = points.detach().reshape(-1, 3).contiguous().numpy()
            inside = _inside_box(flat, lo.numpy(), hi.numpy())
            return torch.from_numpy(inside).reshape(points.shape[:-1])
        return ((points >= lo) & (points <= hi)).all(dim=-1)

    def corners(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Corner indices (N, 8) into ``table`` and trilinear weights (N, 8).

        Points outside the box are clamped to it (callers drop them first). The
        weights are differentiable with respect to ``points``; points that need no
        gradient (mapping, which moves no pose by default) take one compiled pass
        (:func:`_corners`, the same float32 arithmetic) instead of a dozen tensor ops.
        """
        scale = 1.0 / self.voxel_m
        if not points.requires_grad and points.dtype == torch.float32:
            origin = np.asarray(self.origin, dtype=np.float32)
            rows, weights = _corners(points.detach().numpy(), origin, np.float32(scale), self.dims)
            return torch.from_numpy(rows), torch.from_numpy(weights)
        x = (points - torch.as_tensor(self.origin, dtype=points.dtype)) * scale
        hi = torch.tensor(self.dims, dtype=points.dtype)
        x = torch.minimum(torch.clamp(x, min=0.0), hi)
        x0 = torch.minimum(x.detach().floor(), hi - 1).long()
        f = x - x0.to(points.dtype)  # (N, 3) in [0, 1]
        nx, ny, _ = self.vertex_dims
        base = (x0[:, 2] * ny + x0[:, 1]) * nx + x0[:, 0]
        step = torch.tensor(
            [[i + j * nx + k * nx * ny for i in (0, 1) for j in (0, 1) for k in (0, 1)]]
        )
        idx = base[:, None] + step  # (N, 8), corner order of _OFFSETS
        wx = torch.stack([1 - f[:, 0], f[:, 0]], 1)
        wy = torch.stack([1 - f[:, 1], f[:, 1]], 1)
        wz = torch.stack([1 - f[:, 2], f[:, 2]], 1)
        w = (wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]).reshape(-1, 8)
        return idx, w

    def grown(
        self, lo: np.ndarray, hi: np.ndarray, generator: torch.Generator | None = None
    ) -> FeatureGrid:
        """A grid covering at least [lo, hi] and the current box, features kept in place.

        The new origin stays on this grid's vertex lattice, so old vertices map to
        new vertices exactly. New vertices get noise of the table's spread, drawn from
        ``generator`` (pass one: torch's global generator would make a run depend on
        whatever else drew from it).
        """
        lo = np.minimum(lo, self.origin)
        hi = np.maximum(hi, self.origin + self.extent_m)
        shift = np.floor((lo - self.origin) / self.voxel_m).astype(int)  # <= 0
        new_origin = self.origin + shift * self.voxel_m
        new_dims = np.ceil((hi - new_origin) / self.voxel_m - 1e-9).astype(int)
        new = FeatureGrid(new_origin, self.voxel_m, tuple(new_dims), self.channels, 0.0)
        with torch.no_grad():
            std = float(self.table.std()) if self.table.numel() > 1 else 0.01
            new.table.normal_(0, std, generator=generator)
            old = self.table.view(*self.vertex_dims[::-1], self.channels)  # (z, y, x, C)
            nz, ny, nx = new.vertex_dims[::-1]
            view = new.table.view(nz, ny, nx, self.channels)
            ox, oy, oz = -shift
            dx, dy, dz = self.vertex_dims
            view[oz : oz + dz, oy : oy + dy, ox : ox + dx] = old
        return new


class _TrilinearGather(torch.autograd.Function):
    """``out[n] = sum_k w[n, k] * table[idx[n, k]]`` with a scatter-add backward.

    Forward is PyTorch's embedding_bag kernel (fast on CPU). Its own backward sorts
    the indices; one compiled pass over points and corners (:func:`_scatter_corners`)
    accumulates the table's gradient instead (``index_add_`` per corner, as before,
    for other dtypes), and the gradient of the weights (needed only when points move: tracking,
    pose refinement) is computed only when asked for.
    """

    @staticmethod
    def forward(ctx, table: torch.Tensor, idx: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(table, idx, w)
        return F.embedding_bag(idx, table, per_sample_weights=w, mode="sum")

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        table, idx, w = ctx.saved_tensors
        grad_table = grad_w = None
        if ctx.needs_input_grad[0]:
            grad_table = torch.zeros_like(table)
            if grad_out.dtype == w.dtype == table.dtype == torch.float32:
                _scatter_corners(
                    grad_table.numpy(),
                    idx.numpy(),
                    w.detach().contiguous().numpy(),
                    grad_out.contiguous().numpy(),
                )
            else:
                for k in range(idx.shape[1]):
                    grad_table.index_add_(0, idx[:, k], grad_out * w[:, k : k + 1])
        if ctx.needs_input_grad[2]:
            grad_w = torch.stack(
                [
                    (table.index_select(0, idx[:, k]) * grad_out).sum(-1)
                    for k in range(idx.shape[1])
                ],
                dim=1,
            )
        return grad_table, None, grad_w


@njit
def _corners(
    points: np.ndarray, origin: np.ndarray, scale: np.float32, dims: tuple[int, int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`FeatureGrid.corners` of (N, 3) float32 points without gradients: (N, 8)
    int64 table rows and (N, 8) float32 trilinear weights, corner order of
    ``_OFFSETS``, in the tensor version's float32 operations and order."""
    nx, ny, nz = dims
    hi = (np.float32(nx), np.float32(ny), np.float32(nz))
    n = points.shape[0]
    idx = np.empty((n, 8), dtype=np.int64)
    w = np.empty((n, 8), dtype=np.float32)
    x0 = np.empty(3, dtype=np.int64)
    f = np.empty(3, dtype=np.float32)
    for p in range(n):
        for a in range(3):
            x = (points[p, a] - origin[a]) * scale
            x = min(max(x, np.float32(0.0)), hi[a])
            x0[a] = int(min(np.floor(x), hi[a] - np.float32(1.0)))
            f[a] = x - np.float32(x0[a])
        base = (x0[2] * (ny + 1) + x0[1]) * (nx + 1) + x0[0]
        c = 0
        for i in range(2):
            wx = f[0] if i else np.float32(1.0) - f[0]
            for j in range(2):
                wy = f[1] if j else np.float32(1.0) - f[1]
                for k in range(2):
                    wz = f[2] if k else np.float32(1.0) - f[2]
                    idx[p, c] = base + i + j * (nx + 1) + k * (nx + 1) * (ny + 1)
                    w[p, c] = wx * wy * wz
                    c += 1
    return idx, w


@njit
def _inside_box(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) bool: rows of (N, 3) float32 ``points`` within ``lo <= p <= hi`` (3,) on
    every axis."""
    n = points.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for p in range(n):
        ok = True
        for a in range(3):
            x = points[p, a]
            ok = ok and x >= lo[a] and x <= hi[a]
        out[p] = ok
    return out


@njit
def _scatter_corners(
    grad_table: np.ndarray, idx: np.ndarray, w: np.ndarray, grad_out: np.ndarray
) -> None:
    """``grad_table[idx[n, k]] += w[n, k] * grad_out[n]`` over all points n and corners k:
    (V, C) += scatter of (N, 8) rows and weights and (N, C) output gradients."""
    for n in range(idx.shape[0]):
        for k in range(idx.shape[1]):
            row, wk = idx[n, k], w[n, k]
            for c in range(grad_out.shape[1]):
                grad_table[row, c] += wk * grad_out[n, c]


def interpolate(table: torch.Tensor, idx: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """(N, C) features: the weighted sum of the 8 corner rows, as one fused gather."""
    return _TrilinearGather.apply(table, idx, w)
