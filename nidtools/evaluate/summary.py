"""One table over many runs: the rows of a benchmark (sequence x variant).

A run is a folder with the ``metrics.json`` of ``nid evaluate`` and, beside it,
slam's ``log.jsonl`` (for the time per frame). :func:`collect` reads them into
:class:`RunRow` s; :func:`write_csv`, :func:`write_markdown` and :func:`plot_summary`
write the table (CSV at full precision, Markdown rounded for reading) and one figure.
``nid summarize`` and the Snakemake workflow's aggregate rule call these.

Each number is the one ``nid evaluate`` reports, copied, never recomputed: ATE RMSE
(translation cm, rotation deg) and RPE RMSE of the first trajectory in the report,
and the reconstruction metrics when the report has them. A rotation ATE that evaluate
flagged as unreliable (the fit leaves the rotation free: nearly collinear positions)
keeps its value, is marked ``*`` in the Markdown table with a note below it, and
``ate_rot_unreliable`` says so in the CSV.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from nidtools.artifacts.base import atomic_output, check_format
from nidtools.artifacts.slam_log import LOG_FILENAME, frame_records, read_records
from nidtools.errors import ArtifactError
from nidtools.evaluate.report import REPORT_FORMAT, REPORT_VERSION

METRICS_FILENAME = "metrics.json"


@dataclass(frozen=True)
class RunRow:
    """One run's numbers; ``None`` where the run has no such figure."""

    sequence: str
    variant: str
    frames: int | None
    ate_cm: float | None
    ate_rot_deg: float | None
    rpe_trans_cm: float | None
    rpe_rot_deg: float | None
    accuracy_cm: float | None
    completion_cm: float | None
    completion_ratio_pct: float | None
    s_per_frame: float | None
    """Wall time of ``nid slam`` per frame, from ``t_wall_s`` in ``log.jsonl``."""
    ate_rot_unreliable: bool | None = None
    """Evaluate found the rotation ATE unreliable (``alignment.degenerate``); None:
    the report does not say."""


COLUMNS = [f.name for f in fields(RunRow)]
_MD_COLUMNS = [c for c in COLUMNS if c != "ate_rot_unreliable"]  # a mark in "ATE deg"
UNRELIABLE_NOTE = (
    "\\* rotation ATE unreliable: the positions are nearly collinear, so the alignment "
    "leaves the rotation free (`nid evaluate` says so); read RPE deg"
)
_MD_HEADERS = {
    "sequence": "sequence",
    "variant": "variant",
    "frames": "frames",
    "ate_cm": "ATE cm",
    "ate_rot_deg": "ATE deg",
    "rpe_trans_cm": "RPE cm",
    "rpe_rot_deg": "RPE deg",
    "accuracy_cm": "acc. cm",
    "completion_cm": "comp. cm",
    "completion_ratio_pct": "comp. %",
    "s_per_frame": "s/frame",
}


def seconds_per_frame(log_path: Path) -> tuple[int, float] | None:
    """(frames, wall seconds per frame) of a slam ``log.jsonl``; None without timings
    or when it cannot be read (see :func:`wall_seconds_per_frame`)."""
    try:
        records = read_records(log_path)
    except OSError:
        return None
    return wall_seconds_per_frame(records)


def wall_seconds_per_frame(records: list[dict]) -> tuple[int, float] | None:
    """(frames, wall seconds per frame) of a slam log's records; None without timings.

    ``t_wall_s`` restarts at 0 in a resumed run, so the time of each run segment is
    its last record's ``t_wall_s``; frames redone after a resume count once.
    """
    frames: set[int] = set()
    total_s, segment_s = 0.0, 0.0
    for rec in frame_records(records):
        frames.add(int(rec["frame"]))
        t = rec.get("t_wall_s")
        if t is None:
            continue
        if t < segment_s:  # a new run segment
            total_s += segment_s
        segment_s = float(t)
    total_s += segment_s
    if not frames or total_s <= 0:
        return None
    return len(frames), total_s / len(frames)


def _get(doc: dict, *keys: str) -> float | None:
    for key in keys:
        if not isinstance(doc, dict) or doc.get(key) is None:
            return None
        doc = doc[key]
    return float(doc) if isinstance(doc, int | float) else None


def _cm(value_m: float | None) -> float | None:
    return None if value_m is None else 100.0 * value_m


def read_run(run_dir: Path, sequence: str, variant: str) -> RunRow:
    """The row of one run folder (``metrics.json``, optionally ``log.jsonl``).

    Raises:
        ArtifactError: no readable ``metrics.json`` of ``nid evaluate``.
    """
    path = Path(run_dir) / METRICS_FILENAME
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ArtifactError(f"{path} does not exist; run `nid evaluate ... -o {path}`") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"cannot read {path}: {exc}") from None
    if not isinstance(doc, dict):
        raise ArtifactError(f"{path} is not a {REPORT_FORMAT} artifact")
    check_format(path, doc.get("format"), doc.get("version"), REPORT_FORMAT, REPORT_VERSION)
    traj = (doc.get("trajectories") or [{}])[0]
    rec = doc.get("reconstruction") or {}
    timing = seconds_per_frame(Path(run_dir) / LOG_FILENAME)
    matched = _get(traj, "poses", "matched")
    degenerate = (traj.get("alignment") or {}).get("degenerate")
    return RunRow(
        sequence=sequence,
        variant=variant,
        frames=timing[0] if timing else (int(matched) if matched is not None else None),
        ate_cm=_cm(_get(traj, "ate", "trans_m", "rmse")),
        ate_rot_deg=_get(traj, "ate", "rot_deg", "rmse"),
        rpe_trans_cm=_cm(_get(traj, "rpe", "trans_m", "rmse")),
        rpe_rot_deg=_get(traj, "rpe", "rot_deg", "rmse"),
        accuracy_cm=_get(rec, "accuracy_cm"),
        completion_cm=_get(rec, "completion_cm"),
        completion_ratio_pct=_get(rec, "completion_ratio_pct"),
        s_per_frame=timing[1] if timing else None,
        ate_rot_unreliable=None if degenerate is None else bool(degenerate),
    )


def label_runs(run_dirs: list[Path], variants: bool = False) -> list[tuple[Path, str, str]]:
    """(folder, sequence, variant) of each run folder, named by its path.

    ``variants=False``: one run per sequence, ``run/fr1_xyz`` is sequence ``fr1_xyz``,
    variant ``default``. ``variants=True``: folders are ``SEQUENCE/VARIANT``, as the
    workflow writes them (``results/fr1_xyz/no_graph``).
    """
    out = []
    for d in run_dirs:
        name = Path(d).resolve()
        if variants:
            out.append((Path(d), name.parent.name, name.name))
        else:
            out.append((Path(d), name.name, "default"))
    return out


def collect(run_dirs: list[Path], variants: bool = False) -> list[RunRow]:
    """Rows of every run folder, sorted by sequence then variant (see :func:`label_runs`)."""
    rows = [read_run(d, seq, var) for d, seq, var in label_runs(run_dirs, variants)]
    return sorted(rows, key=lambda r: (r.sequence, r.variant))


def _csv_text(rows: list[RunRow]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in asdict(row).items()})
    return buf.getvalue()


def _fmt(value, column: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, str | int):
        return str(value)
    digits = 1 if column == "completion_ratio_pct" else 3 if column == "s_per_frame" else 2
    return f"{value:.{digits}f}"


def _cell(row: RunRow, column: str) -> str:
    text = _fmt(getattr(row, column), column)
    if column == "ate_rot_deg" and row.ate_rot_unreliable and text != "-":
        text += "\\*"
    return text


def markdown_text(rows: list[RunRow]) -> str:
    """The table in Markdown, rounded; unreliable rotation ATEs marked, with a note."""
    cols = _MD_COLUMNS
    head = "| " + " | ".join(_MD_HEADERS[c] for c in cols) + " |"
    rule = "|" + "|".join("---" if c in ("sequence", "variant") else "---:" for c in cols) + "|"
    body = ["| " + " | ".join(_cell(r, c) for c in cols) + " |" for r in rows]
    note = ["", UNRELIABLE_NOTE] if any(r.ate_rot_unreliable for r in rows) else []
    return "\n".join([head, rule, *body, *note]) + "\n"


def write_csv(rows: list[RunRow], path: Path) -> None:
    """The table as CSV, full precision, empty cells for missing figures (atomic)."""
    with atomic_output(Path(path)) as tmp:
        tmp.write_text(_csv_text(rows))


def write_markdown(rows: list[RunRow], path: Path) -> None:
    """The table as a Markdown table, rounded for reading (atomic)."""
    with atomic_output(Path(path)) as tmp:
        tmp.write_text(markdown_text(rows))


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a table written by :func:`write_csv`, as strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_summary(rows: list[RunRow], path: Path) -> None:
    """ATE and s/frame per sequence, one bar per variant, as a PNG (atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sequences = sorted({r.sequence for r in rows})
    variants = sorted({r.variant for r in rows})
    by_key = {(r.sequence, r.variant): r for r in rows}
    width = 0.8 / max(len(variants), 1)
    x = np.arange(len(sequences))
    fig, axes = plt.subplots(1, 2, figsize=(max(6.0, 1.6 * len(sequences) + 3), 4.0))
    for ax, attr, label in (
        (axes[0], "ate_cm", "ATE RMSE (cm)"),
        (axes[1], "s_per_frame", "slam s/frame"),
    ):
        for k, variant in enumerate(variants):
            values = [getattr(by_key.get((s, variant)), attr, None) for s in sequences]
            heights = [np.nan if v is None else v for v in values]
            ax.bar(x + (k - (len(variants) - 1) / 2) * width, heights, width, label=variant)
        ax.set_xticks(x, sequences, rotation=20, ha="right")
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(variants), 4), fontsize="small")
    fig.tight_layout(rect=(0, 0.1, 1, 1))  # room for the legend below the bars
    with atomic_output(Path(path)) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
