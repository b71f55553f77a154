"""Pairing estimated poses with ground-truth poses: by timestamp or by index.

By timestamp, the rule is evo's (:func:`nidtools.association.associate_nearest_evo`):
evo is the reference tool whose numbers ``nid evaluate`` must equal, and it differs
from TUM's one-to-one ``associate.py`` (used for colour-depth pairs in
:mod:`nidtools.datasets.tum`) in subtle ways: the shorter trajectory drives, matches
need not be one-to-one, and the tolerance is inclusive. With trajectories at a frame
rate against 100 Hz motion capture, both rules give the same pairs.

By index, the i-th estimated pose is paired with the i-th ground-truth pose, the
convention of NICE-SLAM and Co-SLAM, whose trajectories have one pose per frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from nidtools.association import associate_nearest_evo
from nidtools.errors import EvaluationError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Matches:
    """Index pairs of estimate and ground truth, and the counts that say how many.

    Attributes:
        idx_est: (K,) int64 indices into the estimate, non-decreasing.
        idx_gt: (K,) int64 indices into the ground truth, non-decreasing.
        mode: ``time`` or ``index``.
        n_est: poses in the estimate.
        n_gt: poses in the ground truth.
        max_abs_dt_s: largest timestamp difference of a pair (0 by index).
    """

    idx_est: np.ndarray
    idx_gt: np.ndarray
    mode: str
    n_est: int
    n_gt: int
    max_abs_dt_s: float

    @property
    def matched(self) -> int:
        """Number of pairs (the poses every metric is computed on)."""
        return len(self.idx_est)

    @property
    def unmatched_estimate(self) -> int:
        """Estimated poses that are in no pair, so count in no metric."""
        return self.n_est - len(np.unique(self.idx_est))

    @property
    def unmatched_gt(self) -> int:
        """Ground-truth poses in no pair (most of them with 100 Hz motion capture)."""
        return self.n_gt - len(np.unique(self.idx_gt))

    @property
    def match_ratio(self) -> float:
        """Share of the estimate's poses that are in a pair."""
        return 1.0 - self.unmatched_estimate / self.n_est if self.n_est else 0.0

    def to_dict(self) -> dict:
        return {
            "mode": self.mode,
            "estimate_poses": self.n_est,
            "gt_poses": self.n_gt,
            "matched": self.matched,
            "unmatched_estimate": self.unmatched_estimate,
            "unmatched_gt": self.unmatched_gt,
            "match_ratio": self.match_ratio,
            "max_abs_dt_s": self.max_abs_dt_s,
        }


def _nearest_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest |a_i - b_j| between two sorted arrays."""
    j = np.clip(np.searchsorted(b, a), 1, max(len(b) - 1, 1))
    gaps = np.abs(a - b[j - 1])
    if len(b) > 1:
        gaps = np.minimum(gaps, np.abs(b[j] - a))
    return float(gaps.min())


def match_by_time(
    stamps_est_s: np.ndarray,
    stamps_gt_s: np.ndarray,
    max_diff_s: float,
    offset_s: float = 0.0,
    est_name: str = "estimate",
) -> Matches:
    """Pairs by nearest timestamp within ``max_diff_s``, evo's rule (see module doc).

    Args:
        stamps_est_s: (N,) non-decreasing estimate stamps, seconds.
        stamps_gt_s: (M,) non-decreasing ground-truth stamps, seconds.
        max_diff_s: largest accepted difference (inclusive).
        offset_s: added to the estimate's stamps first (evo's ``--t_offset``).
        est_name: how the error message names the estimate.

    Raises:
        EvaluationError: no pair at all; the message gives the nearest difference and
            both time spans, which tells a wrong time base from a small offset.
    """
    est = np.asarray(stamps_est_s, dtype=np.float64)
    gt = np.asarray(stamps_gt_s, dtype=np.float64)
    idx_gt, idx_est = associate_nearest_evo(gt, est, max_diff_s, offset_s)
    if len(idx_est) == 0:
        nearest = _nearest_gap(est + offset_s, gt)
        raise EvaluationError(
            f"no pose of {est_name} within {max_diff_s:g} s of a ground-truth pose: "
            f"nearest {nearest:.3g} s (estimate stamps {est[0]:.3f}..{est[-1]:.3f} s"
            f"{f' + offset {offset_s:g} s' if offset_s else ''}, ground truth "
            f"{gt[0]:.3f}..{gt[-1]:.3f} s); {_no_match_hint(est + offset_s, gt)}"
        )
    dt = np.abs(est[idx_est] + offset_s - gt[idx_gt])
    return Matches(idx_est, idx_gt, "time", len(est), len(gt), float(dt.max()))


CLOCK_TIME_S = 1e6
"""Stamps past this are clock times (TUM and Bonn files hold Unix seconds, ~1.3e9); below
it, seconds from the start or frame numbers."""


def _no_match_hint(est_s: np.ndarray, gt_s: np.ndarray) -> str:
    """What to try when no pose pairs up: ``--match index`` only where one side's stamps
    are not clock times (pairing by order then means something); two clock-time spans
    apart are two recordings, where pairing by order would give numbers against the
    wrong sequence."""
    clock = est_s[0] > CLOCK_TIME_S, gt_s[0] > CLOCK_TIME_S
    apart = est_s[-1] < gt_s[0] or gt_s[-1] < est_s[0]
    if all(clock) and apart:
        return (
            "both are clock times that never overlap: is the ground truth of this "
            "recording? (pairing by order would compare two sequences)"
        )
    if all(clock):
        return "check --offset or --max-diff"
    return "check the time base, --offset or --max-diff, or use --match index"


def match_by_index(n_est: int, n_gt: int, est_name: str = "estimate") -> Matches:
    """The i-th estimated pose with the i-th ground-truth pose, for the shorter length.

    A length mismatch is warned about: with one pose per frame it usually means the
    files come from different runs or frame strides.
    """
    n = min(n_est, n_gt)
    if n_est != n_gt:
        log.warning(
            "%s has %d poses, the ground truth %d: matching by index pairs the first %d",
            est_name,
            n_est,
            n_gt,
            n,
        )
    idx = np.arange(n, dtype=np.int64)
    return Matches(idx, idx.copy(), "index", n_est, n_gt, 0.0)
