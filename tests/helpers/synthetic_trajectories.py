"""Synthetic estimates made from real ground truth: noise, drift, offsets, drops, transforms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from nidtools.geometry import interpolate_poses
from nidtools.trajectory import Trajectory, write_tum_trajectory


def random_sim3(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """(4, 4) similarity ``[[scale * R, t], [0, 1]]`` with a random rotation."""
    S = np.eye(4)
    S[:3, :3] = scale * Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    S[:3, 3] = rng.uniform(-3, 3, 3)
    return S


def apply_sim3(S: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """Poses of a trajectory seen in another world frame and scale (rotations stay rigid)."""
    scale = np.cbrt(np.linalg.det(S[:3, :3]))
    R = S[:3, :3] / scale
    out = T_world_cam.copy()
    out[:, :3, :3] = R @ T_world_cam[:, :3, :3]
    out[:, :3, 3] = scale * T_world_cam[:, :3, 3] @ R.T + S[:3, 3]
    return out


def make_estimate(
    gt: Trajectory,
    rng: np.random.Generator,
    *,
    rate_hz: float = 30.0,
    jitter_s: float = 0.006,
    time_offset_s: float = 0.0,
    noise_m: float = 0.01,
    noise_deg: float = 0.5,
    drift_m_per_s: float = 0.02,
    drift_deg_per_s: float = 1.0,
    drop_share: float = 0.1,
    drop_block_s: float = 1.0,
    transform: np.ndarray | None = None,
) -> Trajectory:
    """An estimate of ``gt``: sampled at ``rate_hz`` with jittered stamps, noisy, drifting.

    Poses are interpolated in the ground truth at the sampling times, then perturbed
    by white noise and by a random-walk drift in translation and a yaw drift growing
    with time, randomly dropped (``drop_share`` plus one contiguous block, as a
    tracking loss), moved into another world frame by ``transform`` and stamped
    ``time_offset_s`` late.
    """
    t0, t1 = gt.timestamps_s[0], gt.timestamps_s[-1]
    times = np.arange(t0 + 0.05, t1 - 0.05, 1.0 / rate_hz)
    times = times + rng.uniform(-jitter_s, jitter_s, len(times))
    T, ok = interpolate_poses(gt.timestamps_s, gt.T_world_cam, times, 0.05)
    times, T = times[ok], T[ok]
    T = perturb(T, times, rng, noise_m, noise_deg, drift_m_per_s, drift_deg_per_s)
    keep = rng.random(len(T)) >= drop_share
    if drop_block_s > 0 and times[-1] - times[0] > 3 * drop_block_s:
        start = rng.uniform(times[0], times[-1] - drop_block_s)
        keep &= ~((times >= start) & (times < start + drop_block_s))
    times, T = times[keep], T[keep]
    if transform is not None:
        T = apply_sim3(transform, T)
    return Trajectory(times + time_offset_s, T)


def perturb(
    T_world_cam: np.ndarray,
    times_s: np.ndarray,
    rng: np.random.Generator,
    noise_m: float = 0.01,
    noise_deg: float = 0.5,
    drift_m_per_s: float = 0.02,
    drift_deg_per_s: float = 1.0,
) -> np.ndarray:
    """(N, 4, 4) poses with white noise, a random-walk position drift and a yaw drift."""
    T = T_world_cam.copy()
    n = len(T)
    dt = np.diff(times_s, prepend=times_s[0])
    walk = np.cumsum(rng.normal(0, 1, (n, 3)) * drift_m_per_s * np.sqrt(dt)[:, None], axis=0)
    T[:, :3, 3] += walk + rng.normal(0, noise_m, (n, 3))
    rotvec = rng.normal(0, np.deg2rad(noise_deg), (n, 3))
    rotvec[:, 2] += np.deg2rad(drift_deg_per_s) * (times_s - times_s[0])
    T[:, :3, :3] = T[:, :3, :3] @ Rotation.from_rotvec(rotvec).as_matrix()
    return T


def write(path: Path, traj: Trajectory) -> Path:
    write_tum_trajectory(path, traj)
    return path


def write_matrix(path: Path, T_world_cam: np.ndarray, rows: int = 4) -> Path:
    """One row-major 3x4 (``rows=3``, KITTI) or 4x4 (``rows=4``, Replica) pose per line."""
    flat = T_world_cam[:, :rows, :].reshape(len(T_world_cam), -1)
    path.write_text("\n".join(" ".join(f"{v:.17g}" for v in row) for row in flat) + "\n")
    return path
