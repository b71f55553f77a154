"""Trajectory files: the TUM format (``timestamp tx ty tz qx qy qz qw``) and 4x4-per-line.

Poses are camera-to-world (``T_world_cam``), metres; see :mod:`nidtools.geometry`.
Formats (:data:`TRAJECTORY_FORMATS`): ``tum``, 8 values per line; ``kitti``, a
row-major 3x4 matrix per line (12 values); ``replica``, a row-major 4x4 matrix per
line (16 values, NICE-SLAM's ``traj.txt``). Matrix files carry no timestamps.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nidtools.atomic import atomic_output
from nidtools.errors import DatasetError
from nidtools.geometry import check_shape, pose_from_quat_xyzw, quat_xyzw_from_rotmat
from nidtools.paths import refuse_special

log = logging.getLogger(__name__)


#: Largest magnitude a pose value may have (metres, or a rotation entry) to be evaluated.
MAX_ABS_POSE_VALUE = 1e6


@dataclass(frozen=True)
class Trajectory:
    """Timestamped camera poses.

    Attributes:
        timestamps_s: (N,) float64 seconds, strictly increasing (non-decreasing from
            :func:`read_trajectory`, which keeps repeated stamps).
        T_world_cam: (N, 4, 4) float64 camera-to-world poses.
    """

    timestamps_s: np.ndarray
    T_world_cam: np.ndarray

    def __len__(self) -> int:
        return len(self.timestamps_s)


def _numeric_rows(path: Path, n_cols: int, what: str) -> np.ndarray:
    """(N, n_cols) float64 rows of a whitespace/comma table, ``#`` comments skipped."""
    refuse_special(path, what, DatasetError)
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise DatasetError(f"{what} {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read {what} {path}: {exc}") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != n_cols:
            raise DatasetError(
                f"{what} {path}, line {lineno}: {len(parts)} columns, expected {n_cols}"
            )
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise DatasetError(f"{what} {path}, line {lineno}: not a number in {line!r}") from None
    if not rows:
        raise DatasetError(f"{what} {path} holds no poses")
    return np.asarray(rows, dtype=np.float64)


def read_tum_trajectory(path: Path, what: str = "trajectory") -> Trajectory:
    """Read a TUM-format file (``timestamp tx ty tz qx qy qz qw`` per line).

    Quaternions off unit length by more than 1e-3 are normalised with a warning;
    timestamps must increase strictly.

    Raises:
        DatasetError: missing or empty file, wrong column count, a non-number,
            a zero quaternion or non-increasing timestamps.
    """
    return _tum_from_rows(_numeric_rows(path, 8, what), path, what)


def _tum_from_rows(
    rows: np.ndarray, path: Path, what: str, allow_duplicates: bool = False
) -> Trajectory:
    """A :class:`Trajectory` from (N, 8) TUM rows, with the checks of the TUM reader.

    With ``allow_duplicates``, equal consecutive timestamps are kept with a warning
    (decreasing ones still raise).
    """
    stamps = rows[:, 0]
    steps = np.diff(stamps)
    bad_steps = steps < 0 if allow_duplicates else steps <= 0
    if np.any(bad_steps):
        bad = int(np.argmax(bad_steps))
        raise DatasetError(
            f"{what} {path}: timestamps do not increase at pose {bad + 1} "
            f"({stamps[bad]:.6f} then {stamps[bad + 1]:.6f})"
        )
    if allow_duplicates and np.any(steps == 0):
        first = int(np.argmax(steps == 0))
        log.warning(
            "%s %s: %d duplicate timestamp(s), the first at poses %d and %d (%.6f); both kept",
            what,
            path,
            int((steps == 0).sum()),
            first + 1,
            first + 2,
            stamps[first],
        )
    quat = rows[:, 4:8]
    norm = np.linalg.norm(quat, axis=1)
    if np.any(norm < 1e-9):
        raise DatasetError(
            f"{what} {path}: pose {int(np.argmax(norm < 1e-9)) + 1} has a zero quaternion"
        )
    off = np.abs(norm - 1) > 1e-3
    if np.any(off):
        log.warning(
            "%s %s: %d of %d quaternions are not unit length (worst %.4f); normalised",
            what,
            path,
            int(off.sum()),
            len(norm),
            float(norm[np.argmax(np.abs(norm - 1))]),
        )
    return Trajectory(stamps, pose_from_quat_xyzw(rows[:, 1:4], quat / norm[:, None]))


def read_matrix_trajectory(path: Path, what: str = "trajectory") -> np.ndarray:
    """(N, 4, 4) poses of a file with one row-major 4x4 (16 values) or 3x4 (12) per line."""
    try:
        first = next(
            ln for ln in Path(path).read_text().splitlines() if ln.split("#", 1)[0].strip()
        )
    except FileNotFoundError:
        raise DatasetError(f"{what} {path} does not exist") from None
    except StopIteration:
        raise DatasetError(f"{what} {path} holds no poses") from None
    n_cols = len(first.split("#", 1)[0].replace(",", " ").split())
    if n_cols not in (12, 16):
        raise DatasetError(
            f"{what} {path}: {n_cols} values per line, expected 12 (3x4) or 16 (4x4)"
        )
    rows = _numeric_rows(path, n_cols, what)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = rows[:, :12].reshape(-1, 3, 4)
    return T


#: Trajectory file formats and their values per line.
TRAJECTORY_FORMATS: dict[str, int] = {"tum": 8, "kitti": 12, "replica": 16}


def detect_trajectory_format(path: Path, what: str = "trajectory") -> str:
    """``tum``, ``kitti`` or ``replica`` from the value count of the first data line.

    Raises:
        DatasetError: the file is missing, unreadable, empty, or its first line has
            neither 8, 12 nor 16 values.
    """
    try:
        with open(path) as fh:
            first = next((ln for ln in fh if ln.split("#", 1)[0].strip()), None)
    except FileNotFoundError:
        raise DatasetError(f"{what} {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read {what} {path}: {exc}") from None
    if first is None:
        raise DatasetError(f"{what} {path} holds no poses")
    n_cols = len(first.split("#", 1)[0].replace(",", " ").split())
    for name, count in TRAJECTORY_FORMATS.items():
        if n_cols == count:
            return name
    raise DatasetError(
        f"{what} {path}: {n_cols} values per line, expected 8 (TUM: timestamp tx ty tz "
        f"qx qy qz qw), 12 (KITTI: 3x4 matrix) or 16 (Replica: 4x4 matrix)"
    )


def read_trajectory(
    path: Path, fmt: str = "auto", what: str = "trajectory"
) -> tuple[Trajectory, str]:
    """Read a trajectory file of any format in :data:`TRAJECTORY_FORMATS`.

    Made for evaluation: rows with NaN or inf values are dropped with a warning (as
    TUM's ``evaluate_rpe.py`` does); TUM files get the checks of
    :func:`read_tum_trajectory` (increasing stamps, no zero quaternion, non-unit ones
    normalised with a warning) except that a repeated timestamp is kept with a
    warning: the official fr3/walking_static ground truth has one, and evo keeps both
    poses, so dropping one would change the pairs evo makes. Matrix files
    whose rotation block is off orthonormal by more than 1e-3 are projected onto the
    nearest rotation with a warning (a reflection is refused). Matrix files have no
    timestamps: the frame index (0, 1, ...) stands in for them.

    Args:
        path: the file.
        fmt: ``auto`` (by the value count per line) or one of ``tum``, ``kitti``,
            ``replica``.
        what: how messages name the file ("estimate", "ground truth").

    Returns:
        ``(trajectory, fmt)``: the poses (``T_world_cam``, float64) and the format read.

    Raises:
        DatasetError: missing, unreadable or empty file, a wrong value count on any
            line, a non-number, and the format-specific faults above.
    """
    if fmt == "auto":
        fmt = detect_trajectory_format(path, what)
    if fmt not in TRAJECTORY_FORMATS:
        raise DatasetError(
            f"unknown trajectory format {fmt!r} (known: auto, {', '.join(TRAJECTORY_FORMATS)})"
        )
    rows = _numeric_rows(path, TRAJECTORY_FORMATS[fmt], what)
    finite = np.isfinite(rows).all(axis=1)
    # Pose values (not TUM's timestamps) beyond 1e6 (1000 km; unit quaternions and
    # rotations are <= 1) are garbage: their squares overflow any statistic.
    values = rows[:, 1:] if fmt == "tum" else rows
    sane = finite & (np.abs(np.where(np.isfinite(values), values, 0.0)) <= MAX_ABS_POSE_VALUE).all(
        axis=1
    )
    if not sane.all():
        if not sane.any():
            raise DatasetError(
                f"{what} {path}: every pose has NaN or inf values, or absurd values "
                f"(beyond {MAX_ABS_POSE_VALUE:g}); nothing to evaluate"
            )
        for mask, why in ((~finite, "NaN or inf values"), (finite & ~sane, "absurd values")):
            if mask.any():
                log.warning(
                    "%s %s: dropped %d of %d poses with %s (the first is pose %d)",
                    what,
                    path,
                    int(mask.sum()),
                    len(rows),
                    why if why != "absurd values" else f"values beyond {MAX_ABS_POSE_VALUE:g}",
                    int(np.argmax(mask)) + 1,
                )
        rows = rows[sane]
    if fmt == "tum":
        return _tum_from_rows(rows, path, what, allow_duplicates=True), fmt
    if fmt == "replica":
        bottom = np.abs(rows[:, 12:] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
        if np.any(bottom > 1e-6):
            row = int(np.argmax(bottom > 1e-6))
            raise DatasetError(
                f"{what} {path}: pose {row + 1} has bottom row {rows[row, 12:].tolist()}, "
                f"not [0, 0, 0, 1]; 4x4 matrices must be row-major"
            )
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = rows[:, :12].reshape(-1, 3, 4)
    R = T[:, :3, :3]
    det = np.linalg.det(R)
    if np.any(det <= 0):
        first = int(np.argmax(det <= 0))
        raise DatasetError(
            f"{what} {path}: pose {first + 1} has a rotation block with determinant "
            f"{det[first]:.4g}, not a rotation"
        )
    off = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    bad = off > 1e-3
    if np.any(bad):
        log.warning(
            "%s %s: %d of %d rotation blocks are not orthonormal (worst off by %.4f); "
            "projected onto the nearest rotation",
            what,
            path,
            int(bad.sum()),
            len(R),
            float(off.max()),
        )
        u, _, vt = np.linalg.svd(R[bad])
        T[bad, :3, :3] = u @ vt
    return Trajectory(np.arange(len(T), dtype=np.float64), T), fmt


def format_tum_line(timestamp_s: float, T_world_cam: np.ndarray) -> str:
    """One TUM line for a (4, 4) pose: ``timestamp tx ty tz qx qy qz qw``."""
    t = T_world_cam[:3, 3]
    q = quat_xyzw_from_rotmat(T_world_cam[:3, :3])
    return f"{timestamp_s:.6f} " + " ".join(f"{v:.7f}" for v in (*t, *q))


def format_tum_lines(timestamps_s: np.ndarray, T_world_cam: np.ndarray) -> list[str]:
    """:func:`format_tum_line` of (N,) timestamps and (N, 4, 4) poses, the same text, the
    quaternions made at once: the 818 ground-truth rows ``nid slam`` writes first on fr1/rpy
    took 86-118 ms one at a time, 6 ms so."""
    T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
    if len(T_world_cam) == 0:
        return []
    check_shape(T_world_cam, (None, 4, 4), "T_world_cam")
    q = quat_xyzw_from_rotmat(T_world_cam[:, :3, :3])
    rows = np.concatenate([T_world_cam[:, :3, 3], q], axis=1)
    return [
        f"{t:.6f} " + " ".join(f"{v:.7f}" for v in row)
        for t, row in zip(np.asarray(timestamps_s, dtype=np.float64), rows, strict=True)
    ]


def write_tum_trajectory(path: Path, trajectory: Trajectory, header: str = "") -> None:
    """Write a TUM-format file (atomic: temporary name, then rename)."""
    lines = [f"# {ln}" for ln in header.splitlines()] + ["# timestamp tx ty tz qx qy qz qw"]
    lines += format_tum_lines(trajectory.timestamps_s, trajectory.T_world_cam)
    with atomic_output(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
