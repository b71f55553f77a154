"""Depth revision (paper, Method A): drop depth that sits on a discontinuity.

Kinect-type sensors return mixed or smeared depth where a surface ends. Where the
horizontal or vertical depth difference between neighbouring pixels exceeds
``tau1_m``, the paper zeroes "the subsequent pixel in the gradient direction":
the gradient points towards increasing depth, so that is the *farther* pixel of
the pair, the one behind the edge. Only pairs where both pixels are valid count (a
jump to an invalid 0 is not a depth gradient), and every decision is taken on the
input depth, so the result does not depend on scan order. Depth outside
``[min_depth_m, max_depth_m]`` is then cleared as well.
"""

from __future__ import annotations

import numpy as np

from nidtools.geometry import check_shape


def revise_depth(
    depth_m: np.ndarray, tau1_m: float, min_depth_m: float = 0.0, max_depth_m: float = np.inf
) -> np.ndarray:
    """Revised copy of a depth image.

    Args:
        depth_m: (H, W) float32 metres, 0 = invalid.
        tau1_m: gradient threshold tau_1 in metres per pixel.
        min_depth_m, max_depth_m: valid range; depth outside becomes 0.

    Returns:
        (H, W) float32 metres, 0 where removed or invalid.
    """
    check_shape(depth_m, (None, None), "depth_m")
    d = np.asarray(depth_m, dtype=np.float32)
    valid = d > 0
    drop = np.zeros(d.shape, dtype=bool)
    # Horizontal pairs (v, u) - (v, u+1) and vertical pairs (v, u) - (v+1, u).
    for axis in (1, 0):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        a_t, b_t = tuple(a), tuple(b)
        both = valid[a_t] & valid[b_t]
        step = d[b_t] - d[a_t]
        drop[b_t] |= both & (step > tau1_m)  # depth grows towards +u / +v
        drop[a_t] |= both & (step < -tau1_m)  # depth grows towards -u / -v
    out = np.where(drop, np.float32(0), d)
    out[(out < min_depth_m) | (out > max_depth_m)] = 0
    return out
