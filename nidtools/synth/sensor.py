"""A Kinect-like depth sensor model applied to exact rendered depth.

* Axial noise with the standard deviation of Nguyen et al. (3DIMPVT 2012) for the
  Kinect v1: ``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` metres, growing with z^2.
* Missing depth: outside ``[min_range_m, max_range_m]``; at grazing angles
  (``|cos(incidence)| < 0.2``); on the far side of depth discontinuities (the
  sensor's shadow and mixed pixels), with probability 0.7; and 0.3% at random.
* Colour: Gaussian noise of 1.5/255; optionally an auto-exposure gain per frame
  (:func:`exposure_gains`).
"""

from __future__ import annotations

import cv2
import numpy as np

from nidtools.camera import depth_sigma_m


def kinect_depth(
    depth_m: np.ndarray,
    cos_incidence: np.ndarray,
    rng: np.random.Generator,
    min_range_m: float = 0.4,
    max_range_m: float = 5.0,
) -> np.ndarray:
    """(H, W) float32 noisy depth with holes (0) from exact (H, W) depth (inf = no hit)."""
    z = np.where(np.isfinite(depth_m), depth_m, 0).astype(np.float32)
    sigma = depth_sigma_m(z)
    noisy = z + rng.standard_normal(z.shape).astype(np.float32) * sigma
    valid = (z >= min_range_m) & (z <= max_range_m) & (cos_incidence >= 0.2)
    # Far side of a discontinuity: a 3x3 neighbour is nearer by more than 4% of z.
    near = cv2.erode(np.where(z > 0, z, np.float32(1e6)), np.ones((3, 3), np.uint8))
    edge = (z - near) > 0.04 * z
    valid &= ~(edge & (rng.random(z.shape) < 0.7))
    valid &= rng.random(z.shape) >= 0.003
    return np.where(valid, noisy, 0).astype(np.float32)


def noisy_color(color: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float [0, 1] -> the same with sensor noise."""
    return color + rng.standard_normal(color.shape).astype(np.float32) * np.float32(1.5 / 255)


def exact_depth(
    depth_m: np.ndarray, min_range_m: float = 0.0, max_range_m: float = np.inf
) -> np.ndarray:
    """Noise-free depth: inf (no hit) and out-of-range become 0."""
    z = np.where(np.isfinite(depth_m), depth_m, 0).astype(np.float32)
    return np.where((z >= min_range_m) & (z <= max_range_m), z, 0).astype(np.float32)


EXPOSURE_PERIOD_S = 2.0
"""Time scale of the auto-exposure's swings (a camera settles in a second or two)."""


def exposure_gains(times_s: np.ndarray, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """(N,) colour gains of an auto-exposure that wanders smoothly within
    ``exp(+-amplitude)``: a sum of three sines of random phase with periods of
    ``EXPOSURE_PERIOD_S`` and two longer ones, normalised to [-1, 1] (all ones for 0)."""
    t = np.asarray(times_s, dtype=np.float64)
    if amplitude <= 0 or len(t) == 0:
        return np.ones(len(t), dtype=np.float32)
    phases = rng.uniform(0, 2 * np.pi, 3)
    periods = EXPOSURE_PERIOD_S * np.array([1.0, 2.3, 4.1])
    wave = sum(np.sin(2 * np.pi * t / p + ph) for p, ph in zip(periods, phases, strict=True))
    return np.exp(amplitude * wave / 3.0).astype(np.float32)
