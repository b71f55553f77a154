"""Matching two lists of timestamps."""

from __future__ import annotations

import numpy as np


def associate_greedy(
    stamps_a_s: np.ndarray, stamps_b_s: np.ndarray, max_difference_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one nearest-timestamp matches, as the TUM benchmark's ``associate.py``.

    All pairs closer than ``max_difference_s`` are ranked by their difference and
    taken greedily, each stamp used at most once.

    Args:
        stamps_a_s: (N,) timestamps, seconds.
        stamps_b_s: (M,) timestamps, seconds.
        max_difference_s: pairs must differ by strictly less than this.

    Returns:
        ``(idx_a, idx_b)``: matched index pairs, sorted by ``idx_a``.
    """
    a = np.asarray(stamps_a_s, dtype=np.float64)
    b = np.asarray(stamps_b_s, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order_b = np.argsort(b, kind="stable")
    b_sorted = b[order_b]
    lo = np.searchsorted(b_sorted, a - max_difference_s, side="left")
    hi = np.searchsorted(b_sorted, a + max_difference_s, side="right")
    counts = hi - lo
    ia = np.repeat(np.arange(len(a)), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    ib_sorted = np.repeat(lo, counts) + offsets
    diff = np.abs(a[ia] - b_sorted[ib_sorted])
    keep = diff < max_difference_s
    ia, ib, diff = ia[keep], order_b[ib_sorted[keep]], diff[keep]
    # Greedy over candidate pairs (a handful per stamp), not over pixels or poses.
    used_a = np.zeros(len(a), dtype=bool)
    used_b = np.zeros(len(b), dtype=bool)
    out_a, out_b = [], []
    for k in np.lexsort((ib, ia, diff)):
        i, j = ia[k], ib[k]
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            out_a.append(i)
            out_b.append(j)
    out_a_arr = np.asarray(out_a, dtype=np.int64)
    out_b_arr = np.asarray(out_b, dtype=np.int64)
    order = np.argsort(out_a_arr, kind="stable")
    return out_a_arr[order], out_b_arr[order]
