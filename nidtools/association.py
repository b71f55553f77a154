"""Matching two lists of timestamps: TUM's associate.py (datasets) and evo's rule (metrics)."""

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


def associate_nearest_evo(
    stamps_ref_s: np.ndarray,
    stamps_est_s: np.ndarray,
    max_diff_s: float,
    offset_est_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-timestamp matches exactly as evo's ``sync.associate_trajectories``.

    Reproduces evo (``evo_ape``/``evo_rpe``, ``evo.core.sync``, v1.28-1.38) bit for bit,
    so that metrics computed on the matches equal evo's:

    * the trajectory with *fewer* poses drives the matching (the estimate when both
      have the same count); each of its stamps takes the nearest stamp of the other
      one if the difference is ``<= max_diff_s`` (inclusive, unlike TUM's
      ``associate.py`` which requires ``<``);
    * matches are **not** one-to-one: two stamps of the shorter trajectory may take
      the same stamp of the longer one;
    * on a tie the earlier stamp wins;
    * ``offset_est_s`` is evo's ``offset_2`` (``--t_offset``): it is added to the
      estimate's stamps, which evo implements by adding it to the longer trajectory's
      stamps, or subtracting it from them when the reference is the longer one. The
      same floating-point operations are done here, in the same order.

    Args:
        stamps_ref_s: (N,) non-decreasing reference (ground-truth) stamps, seconds.
        stamps_est_s: (M,) non-decreasing estimate stamps, seconds.
        max_diff_s: largest accepted difference, seconds.
        offset_est_s: time offset of the estimate, seconds.

    Returns:
        ``(idx_ref, idx_est)``: (K,) int64 index pairs, in increasing order of the
        shorter trajectory's index (so both are non-decreasing).
    """
    ref = np.asarray(stamps_ref_s, dtype=np.float64)
    est = np.asarray(stamps_est_s, dtype=np.float64)
    if len(ref) == 0 or len(est) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    est_longer = len(est) > len(ref)
    short, long_ = (ref, est) if est_longer else (est, ref)
    stamps_2 = long_ + (offset_est_s if est_longer else -offset_est_s)
    inside = (short >= stamps_2[0] - max_diff_s) & (short <= stamps_2[-1] + max_diff_s)
    idx = np.minimum(np.searchsorted(stamps_2, short, side="right"), len(stamps_2) - 1)
    diff_ub = stamps_2[idx] - short
    diff_lb = np.where(idx > 0, short - stamps_2[np.maximum(idx - 1, 0)], np.inf)
    take_ub = (diff_ub <= max_diff_s) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_diff_s) & (diff_lb <= diff_ub)
    ok = inside & (take_ub | take_lb)
    i_short = np.flatnonzero(ok).astype(np.int64)
    i_long = np.where(take_ub, idx, idx - 1)[ok].astype(np.int64)
    return (i_short, i_long) if est_longer else (i_long, i_short)
