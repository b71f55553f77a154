"""Procedural, seamlessly tiling textures with detail at several scales.

Photometric tracking needs texture at the scales a pixel sees (millimetres up close,
centimetres across the room), so each texture sums band-limited noise octaves
(Gaussian-filtered white noise, wrapped so that it tiles) over a base colour, plus
a structured pattern per surface kind (planks, tiles, posters, stripes).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Texture:
    """An RGB tile in [0, 1] covering ``period_m`` x ``period_m`` of a surface."""

    image: np.ndarray  # (S, S, 3) float32
    period_m: float


def _octaves(rng: np.random.Generator, size: int, sigmas_px: tuple[float, ...]) -> np.ndarray:
    """(size, size) zero-mean noise, unit std, summed over the given blur scales.

    Each octave is white noise blurred by a Gaussian in the Fourier domain, which
    wraps around exactly, so the tile is seamless.
    """
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    f2 = fx**2 + fy**2
    out = np.zeros((size, size), np.float32)
    for k, s in enumerate(sigmas_px):
        spec = np.fft.rfft2(rng.standard_normal((size, size)))
        n = np.fft.irfft2(spec * np.exp(-2 * (np.pi * s) ** 2 * f2), s=(size, size))
        out += (n / (n.std() + 1e-12) * (0.8**k)).astype(np.float32)
    return out / (out.std() + 1e-8)


def make_texture(
    rng: np.random.Generator, kind: str, size: int = 512, period_m: float = 2.0
) -> Texture:
    """A texture of one of the kinds ``floor``, ``wall``, ``wood``, ``box``, ``cloth``."""
    base = rng.uniform(0.25, 0.75, 3).astype(np.float32)
    tint = rng.uniform(-1, 1, 3).astype(np.float32)
    noise = _octaves(rng, size, (32, 12, 4, 1.5))
    img = base + 0.09 * noise[..., None] * (1 + 0.5 * tint)
    v, u = np.mgrid[0:size, 0:size].astype(np.float32) / size  # [0, 1) across the tile
    if kind == "floor":  # planks: bands of different tone with seams
        n_planks = 8
        plank = np.floor(v * n_planks).astype(int)
        tone = rng.uniform(-0.12, 0.12, n_planks).astype(np.float32)[plank]
        seam = (np.abs(v * n_planks - np.round(v * n_planks)) < 0.03).astype(np.float32)
        grain = _octaves(rng, size, (1.0,))
        img = img + tone[..., None] + 0.04 * grain[..., None] - 0.25 * seam[..., None]
    elif kind == "wall":  # posters: a few rectangles of other colours
        for _ in range(4):
            x0, y0 = rng.uniform(0, 0.8, 2)
            w, h = rng.uniform(0.08, 0.2, 2)
            inside = (u > x0) & (u < x0 + w) & (v > y0) & (v < y0 + h)
            colour = rng.uniform(0.05, 0.95, 3).astype(np.float32)
            img[inside] = colour + 0.15 * _octaves(rng, size, (3, 1))[inside][:, None]
    elif kind == "box":  # print: stripes and a checker
        stripes = np.sin(2 * np.pi * (u * rng.integers(3, 9) + v * rng.integers(0, 4))) > 0
        img = img + 0.12 * stripes[..., None].astype(np.float32) * tint
        checker = ((np.floor(u * 16) + np.floor(v * 16)) % 2).astype(np.float32)
        img = img + 0.05 * (checker[..., None] - 0.5)
    elif kind == "wood":
        rings = np.sin(2 * np.pi * (u * 24 + 1.5 * _octaves(rng, size, (40,))))
        img = img + 0.07 * rings[..., None]
    elif kind == "cloth":
        weave = np.sin(2 * np.pi * u * 96) * np.sin(2 * np.pi * v * 96)
        img = img + 0.05 * weave[..., None]
    return Texture(np.clip(img, 0.02, 0.98).astype(np.float32), period_m)


def sample(texture: Texture, uv_m: np.ndarray) -> np.ndarray:
    """Bilinear lookup, tiling. uv_m: (N, 2) surface coordinates in metres -> (N, 3).

    OpenCV's remap does the gather, several times faster than numpy fancy indexing.
    """
    if len(uv_m) == 0:
        return np.zeros((0, 3), np.float32)
    scale = texture.image.shape[0] / texture.period_m
    n = len(uv_m)
    cols = 1024  # remap wants maps under 32767 per side: lay the N lookups out as rows
    rows = -(-n // cols)
    maps = np.zeros((2, rows * cols), np.float32)
    maps[0, :n] = uv_m[:, 0] * scale - 0.5
    maps[1, :n] = uv_m[:, 1] * scale - 0.5
    out = cv2.remap(
        texture.image,
        maps[0].reshape(rows, cols),
        maps[1].reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return out.reshape(-1, 3)[:n]
