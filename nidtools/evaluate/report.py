"""The result of ``nid evaluate``: a readable table and the same numbers as JSON.

The JSON (``format: nid-evaluate``, version 1) states every convention the numbers
depend on, next to them: pairing (``match``, ``max_diff_s``, ``offset_s``), alignment
(``align``, ``align_first``), RPE steps (``delta``, ``delta_unit``, ``pairs``), units,
per estimate the counts of matched and unmatched poses, and the fully resolved config.
Trajectory errors are in metres and degrees there; the table shows cm and degrees.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from nidtools import __version__
from nidtools.config import Config, to_dict
from nidtools.evaluate.reconstruction import ReconstructionResult
from nidtools.evaluate.trajectory_metrics import TrajectoryResult, resolved_pairs

REPORT_FORMAT = "nid-evaluate"
REPORT_VERSION = 1

_ALIGN_TEXT = {
    "se3": "SE(3)-aligned (Umeyama)",
    "sim3": "Sim(3)-aligned (Umeyama, with scale)",
    "origin": "aligned at the first pose",
    "none": "not aligned",
}


def _clean(value):
    """JSON-safe copy: NaN/inf become null (JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


@dataclass
class EvaluationReport:
    """Everything one ``nid evaluate`` run measured, and the config it used.

    Attributes:
        config: the fully resolved config (its ``evaluate`` section holds the conventions).
        gt: the ground-truth trajectory file, or ``None`` without trajectories.
        gt_format: its format; ``gt_poses`` its pose count.
        trajectories: one result per estimate, in the order given.
        reconstruction: the mesh metrics, or ``None``.
    """

    config: Config
    gt: str | None = None
    gt_format: str | None = None
    gt_poses: int = 0
    trajectories: list[TrajectoryResult] = field(default_factory=list)
    reconstruction: ReconstructionResult | None = None

    # ------------------------------------------------------------------ conventions
    def conventions(self) -> dict:
        """The conventions of the trajectory metrics, as stated in the JSON."""
        cfg = self.config.evaluate
        modes = sorted({r.matches.mode for r in self.trajectories})
        return {
            "match": modes[0] if len(modes) == 1 else "per estimate (see poses.mode)",
            "association": (
                "nearest timestamp, evo's sync.associate_trajectories rule: the trajectory "
                "with fewer poses drives, |dt| <= max_diff_s"
                if "time" in modes
                else "by index: i-th estimate pose with i-th ground-truth pose"
            ),
            "max_diff_s": cfg.max_diff_s,
            "offset_s": cfg.offset_s,
            "align": cfg.align,
            "align_first": cfg.align_first,
            "alignment_fit": "Umeyama least squares on camera positions",
            "delta": cfg.delta,
            "delta_unit": cfg.delta_unit,
            "pairs": resolved_pairs(cfg),
            "ate": "||t_gt - t_est|| after alignment (m); angle of R_gt^T R_est (deg)",
            "rpe": "E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j) on the aligned estimate; ||t(E)|| (m), "
            "angle of R(E) (deg)",
            "statistics": "rmse = sqrt(mean(e^2)); std is the population std",
            "motion": f"over pairs (i, i + {cfg.motion_window}) of matched poses: sum of "
            "estimated over sum of true rotation angles and translation lengths; drift: "
            "RPE RMSE over pairs 1 s apart (every pose a start), per second",
        }

    # ------------------------------------------------------------------------ table
    def lines(self) -> list[str]:
        """The readable table: ATE and RPE rows per estimate, then reconstruction."""
        out: list[str] = []
        if self.trajectories:
            out += self._trajectory_lines()
        if self.reconstruction is not None:
            out += _reconstruction_lines(self.reconstruction)
        return out

    def _trajectory_lines(self) -> list[str]:
        cfg = self.config.evaluate
        results = self.trajectories
        modes = {r.matches.mode for r in results}
        how = []
        if "time" in modes:
            off = f", estimate offset {cfg.offset_s:+g} s" if cfg.offset_s else ""
            how.append(f"by timestamp within {cfg.max_diff_s:g} s (evo's rule){off}")
        if "index" in modes:
            how.append("by index")
        first = results[0].alignment
        fit = "" if first.mode in ("none", "origin") else f" on {_fit_text(cfg.align_first)}"
        out = [
            f"ground truth {self.gt} ({self.gt_format}, {self.gt_poses} poses); poses paired "
            f"{' and '.join(how)}",
        ]
        w = max(8, *(len(r.name) for r in results))
        matched = [
            f"{r.matches.n_est - r.matches.unmatched_estimate}/{r.matches.n_est} "
            f"({100 * r.matches.match_ratio:.1f}%)"
            for r in results
        ]
        mw = max(7, *(len(m) for m in matched))
        out.append(f"ATE, {_ALIGN_TEXT[cfg.align]}{fit}: translation [cm], rotation [deg]")
        out.append(
            f"{'estimate':<{w}}  {'matched':<{mw}}  "
            + " ".join(f"{h:>8}" for h in ("rmse", "mean", "median", "std", "min", "max"))
            + f"  {'rot rmse':>8} {'rot mean':>8}"
            + ("  scale" if cfg.align == "sim3" else "")
        )
        for r, m in zip(results, matched, strict=True):
            a, rot = r.ate_trans_m, r.ate_rot_deg
            out.append(
                f"{r.name:<{w}}  {m:<{mw}}  "
                + " ".join(f"{100 * v:8.3f}" for v in (a.rmse, a.mean, a.median, a.std))
                + " "
                + " ".join(f"{100 * v:8.3f}" for v in (a.min, a.max))
                + f"  {rot.rmse:8.3f} {rot.mean:8.3f}"
                + (f"  {r.alignment.scale:.4f}" if cfg.align == "sim3" else "")
            )
        for r in results:
            if r.rotation_degenerate:
                out.append(f"note: {r.name}: {r.rotation_note}")
            if r.rotation_turn_note:
                out.append(f"note: {r.name}: {r.rotation_turn_note}")
            if r.body_rotation_deg is not None:
                out.append(
                    f"note: {r.name}: the ground truth's body frame is turned "
                    f"{r.body_rotation_deg:.1f} deg from the camera (a marker frame); that "
                    "constant rotation was fitted and removed before the rotation errors, "
                    "RPE and drift (evaluate.body_rotation; positions untouched)"
                )
        unit = "frames" if cfg.delta_unit == "f" else "s"
        out.append(
            f"RPE, delta {cfg.delta:g} {unit}, {resolved_pairs(cfg)} pairs: "
            f"translation [cm], rotation [deg]"
        )
        out.append(
            f"{'estimate':<{w}}  {'pairs':>7} "
            + " ".join(f"{h:>8}" for h in ("rmse", "mean", "rot rmse", "rot mean"))
        )
        for r in results:
            if r.rpe is None:
                out.append(f"{r.name:<{w}}  {0:>7} {'(' + r.rpe_note + ')'}")
                continue
            t, rot = r.rpe.trans_m, r.rpe.rot_deg
            out.append(
                f"{r.name:<{w}}  {r.rpe.pairs:>7} "
                f"{100 * t.rmse:8.3f} {100 * t.mean:8.3f} {rot.rmse:8.3f} {rot.mean:8.3f}"
            )
        motions = [r for r in results if r.motion is not None]
        if motions:
            k = motions[0].motion.window_frames  # type: ignore[union-attr]
            out.append(
                f"motion over {k}-frame windows, estimate / ground truth (1 = as far as the "
                "camera moved; true motion per window beside it), drift per second:"
            )
            out.append(
                f"{'estimate':<{w}}  {'rotation':>8} {'true deg':>8} {'transl.':>8} "
                f"{'true cm':>8}  {'cm/s':>7} {'deg/s':>7}"
            )
            for r in motions:
                ms = r.motion
                assert ms is not None
                drift = (
                    f"{100 * ms.drift_trans_m_per_s:7.3f} {ms.drift_rot_deg_per_s:7.3f}"
                    if ms.drift_trans_m_per_s is not None and ms.drift_rot_deg_per_s is not None
                    else f"{'-':>7} {'-':>7}"
                )
                out.append(
                    f"{r.name:<{w}}  {ms.rot_ratio:7.3f}x {ms.gt_rot_deg:8.2f} "
                    f"{ms.trans_ratio:7.3f}x {100 * ms.gt_trans_m:8.2f}  {drift}"
                )
        return out

    # ------------------------------------------------------------------------- JSON
    def to_dict(self) -> dict:
        """The JSON document (plain data; NaN as ``None``)."""
        doc = {
            "format": REPORT_FORMAT,
            "version": REPORT_VERSION,
            "nidtools_version": __version__,
            "gt": self.gt,
            "gt_format": self.gt_format,
            "gt_poses": self.gt_poses,
            "conventions": self.conventions() if self.trajectories else None,
            "units": {"translation": "m", "rotation": "deg", "reconstruction": "cm, %"},
            "trajectories": [r.to_dict() for r in self.trajectories],
            "reconstruction": self.reconstruction.to_dict() if self.reconstruction else None,
            "config": to_dict(self.config),
        }
        return _clean(doc)

    def write_json(self, path: Path) -> None:
        """Write :meth:`to_dict` to ``path`` atomically.

        Raises:
            ArtifactError: the file cannot be written.
        """
        from nidtools.artifacts.base import atomic_output

        with atomic_output(Path(path)) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    def plot(self, path: Path) -> None:
        """Write the trajectory plot (see :mod:`nidtools.evaluate.plot`)."""
        from nidtools.evaluate.plot import plot_trajectories

        plot_trajectories(self.trajectories, path)


def _fit_text(align_first: int | None) -> str:
    return "all pairs" if align_first is None else f"the first {align_first} pairs"


def _reconstruction_lines(r: ReconstructionResult) -> list[str]:
    cull = (
        f"culled to {r.cull_views} ground-truth frusta (kept {100 * r.kept_face_share:.1f}% "
        f"of its faces)"
        if r.culled
        else "not culled"
    )
    out = [
        f"reconstruction {r.mesh} vs {r.gt_mesh}: {r.samples} samples per mesh "
        f"(seed {r.seed}), {cull}",
    ]
    line = (
        f"accuracy {r.accuracy_cm:.3f} cm | completion {r.completion_cm:.3f} cm | "
        f"completion ratio {r.completion_ratio_pct:.2f}% (< {100 * r.threshold_m:g} cm)"
    )
    if r.depth_l1_cm is not None:
        line += f" | depth L1 {r.depth_l1_cm:.3f} cm ({r.depth_l1_views} views)"
    out.append(line)
    return out
