"""Trajectory files: the TUM format (``timestamp tx ty tz qx qy qz qw``) and 4x4-per-line.

Poses are camera-to-world (``T_world_cam``), metres; see :mod:`nidtools.geometry`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nidtools.errors import DatasetError
from nidtools.geometry import pose_from_quat_xyzw, quat_xyzw_from_rotmat

log = logging.getLogger("nidtools")


@dataclass(frozen=True)
class Trajectory:
    """Timestamped camera poses.

    Attributes:
        timestamps_s: (N,) float64 seconds, strictly increasing.
        T_world_cam: (N, 4, 4) float64 camera-to-world poses.
    """

    timestamps_s: np.ndarray
    T_world_cam: np.ndarray

    def __len__(self) -> int:
        return len(self.timestamps_s)


def _numeric_rows(path: Path, n_cols: int, what: str) -> np.ndarray:
    """(N, n_cols) float64 rows of a whitespace/comma table, ``#`` comments skipped."""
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
    rows = _numeric_rows(path, 8, what)
    stamps = rows[:, 0]
    if np.any(np.diff(stamps) <= 0):
        bad = int(np.argmax(np.diff(stamps) <= 0))
        raise DatasetError(
            f"{what} {path}: timestamps do not increase at pose {bad + 1} "
            f"({stamps[bad]:.6f} then {stamps[bad + 1]:.6f})"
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


def format_tum_line(timestamp_s: float, T_world_cam: np.ndarray) -> str:
    """One TUM line for a (4, 4) pose: ``timestamp tx ty tz qx qy qz qw``."""
    t = T_world_cam[:3, 3]
    q = quat_xyzw_from_rotmat(T_world_cam[:3, :3])
    return f"{timestamp_s:.6f} " + " ".join(f"{v:.7f}" for v in (*t, *q))


def write_tum_trajectory(path: Path, trajectory: Trajectory, header: str = "") -> None:
    """Write a TUM-format file (atomic: temporary name, then rename)."""
    from nidtools.artifacts.base import atomic_output

    lines = [f"# {ln}" for ln in header.splitlines()] + ["# timestamp tx ty tz qx qy qz qw"]
    lines += [
        format_tum_line(t, T)
        for t, T in zip(trajectory.timestamps_s, trajectory.T_world_cam, strict=True)
    ]
    with atomic_output(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
