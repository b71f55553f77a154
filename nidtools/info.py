"""``nid info``: a human summary of any artifact or result file."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import h5py
import numpy as np

from nidtools.artifacts.frames import open_h5
from nidtools.errors import ArtifactError


def _fmt_bytes(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1000
    return f"{n:.1f} GB"


def describe_frames(path: Path) -> list[str]:
    """Summary lines of a ``frames.h5``."""
    from nidtools.artifacts.frames import FramesReader

    with FramesReader(path) as r:
        a = r.attrs
        cam = r.camera
        n = len(r)
        ts = r.timestamps_s
        names = r.class_names
        det = r.detections()
        dyn = det[det["dynamic"] == 1] if len(det) else det
        lines = [
            f"{path}: {a['format']} v{a['format_version']} ({_fmt_bytes(path.stat().st_size)}), "
            f"written by nidtools {a.get('nidtools_version', '?')} at {a.get('created_utc', '?')}",
            f"frames: {n} at {cam.width}x{cam.height}, "
            + (f"{ts[0]:.3f} .. {ts[-1]:.3f} s ({ts[-1] - ts[0]:.1f} s)" if n else "none"),
            f"camera: fx {cam.fx:g} fy {cam.fy:g} cx {cam.cx:g} cy {cam.cy:g}"
            + (" (undistorted from the raw images)" if a.get("undistorted") else ""),
            f"source: {a.get('layout', '?')} dataset {a.get('dataset_dir', '?')}"
            + (
                f", {a['skipped_no_depth']} colour frames skipped for lack of depth"
                if a.get("skipped_no_depth")
                else ""
            ),
            f"ground truth: {int(r.has_gt.sum())} of {n} frames",
        ]
        seg = a.get("segmenter", "?")
        model = (
            f", model {a['model_path']} (sha256 {a['model_sha256'][:12]}…)"
            if a.get("model_sha256")
            else ""
        )
        lines.append(f"segmenter: {seg}{model}")
        if len(det):
            per_class = Counter(names[c] if c < len(names) else str(c) for c in det["class_id"])
            top = ", ".join(f"{k} {v}" for k, v in per_class.most_common(8))
            lines.append(f"detections: {len(det)} ({len(dyn)} dynamic) - {top}")
        if n:
            # Mask coverage from a sample of frames, so large files stay quick to summarise.
            idx = np.unique(np.linspace(0, n - 1, min(n, 50)).astype(int))
            share = [float(r.read_field("mask", i).mean()) for i in idx]
            lines.append(
                f"dynamic mask: {100 * np.mean(share):.1f}% of pixels on average, "
                f"max {100 * np.max(share):.1f}% (over {len(idx)} sampled frames)"
            )
        versions = json.loads(a.get("package_versions", "{}"))
        if versions:
            lines.append("packages: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
        presets = r.config_dict.get("presets") or []
        lines.append(
            f"config: presets {', '.join(presets) or 'none'}; `nid info --show-config` prints it"
        )
    return lines


def describe_trajectory(path: Path) -> list[str]:
    from nidtools.trajectory import read_trajectory

    traj, fmt = read_trajectory(path, "auto")
    t = traj.T_world_cam[:, :3, 3]
    length = float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum())
    ts = traj.timestamps_s
    span = f" over {ts[-1] - ts[0]:.2f} s" if fmt == "tum" else ""
    return [f"{path}: {fmt} trajectory, {len(traj)} poses{span}, path length {length:.3f} m"]


def describe_mesh(path: Path) -> list[str]:
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on bad files
        raise ArtifactError(f"cannot read mesh {path}: {exc}") from None
    lo, hi = mesh.bounds if len(mesh.vertices) else (np.zeros(3), np.zeros(3))
    colours = "with" if getattr(mesh.visual, "kind", None) == "vertex" else "without"
    return [
        f"{path}: mesh, {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, "
        f"{colours} vertex colours",
        "bounds: "
        + " .. ".join("(" + ", ".join(f"{v:.3f}" for v in b) + ")" for b in (lo, hi))
        + " m",
    ]


def describe_checkpoint(path: Path) -> list[str]:
    """Summary lines of a slam ``ckpt.pt``."""
    from nidtools.slam.checkpoint import load_checkpoint

    payload = load_checkpoint(path)
    state = payload["state"]
    geo = state.get("map_geometry") or {}
    lines = [
        f"{path}: {payload['format']} v{payload['format_version']} "
        f"({_fmt_bytes(path.stat().st_size)}), "
        f"written by nidtools {payload.get('nidtools_version', '?')}",
        f"frames: {len(state['poses'])} tracked, next frame {state['next_frame']}, "
        f"{len(state['keyframes'])} keyframes; from {payload.get('frames_path', '?')}",
    ]
    if geo:
        g = geo["coarse"]
        lo = np.asarray(g["origin"])
        hi = lo + np.asarray(g["dims"]) * g["voxel_m"]
        lines.append(
            "map: "
            + ", ".join(f"{k} {v['voxel_m']:g} m x {v['channels']} ch" for k, v in geo.items())
            + " over ("
            + ", ".join(f"{x:.2f}" for x in lo)
            + ") .. ("
            + ", ".join(f"{x:.2f}" for x in hi)
            + ") m"
        )
    lines.append("config: `nid info --show-config` prints it")
    return lines


def describe_masks(path: Path) -> list[str]:
    """Summary of a ``masks.h5`` (``nid slam --save-masks``)."""
    from nidtools.artifacts.masks import MOTION, SEGMENTER, read_masks

    frames, codes = read_masks(path)
    n = len(frames)
    lines = [f"{path}: dynamic masks of nid slam, {n} frames"]
    if n:
        h, w = codes.shape[1:]
        seg = (codes == SEGMENTER).mean(axis=(1, 2))
        mot = (codes == MOTION).mean(axis=(1, 2))
        lines += [
            f"  {w}x{h}, frames {int(frames[0])}-{int(frames[-1])}",
            f"  segmenter: {100 * seg.mean():.2f}% of a frame on average "
            f"({int((seg > 0).sum())} frames with any)",
            f"  motion only: {100 * mot.mean():.2f}% of a frame on average "
            f"({int((mot > 0).sum())} frames with any)",
        ]
    return lines


def describe(path: Path) -> list[str]:
    """Summary lines of a nidtools artifact or result file.

    Raises:
        ArtifactError: missing file, or one that is not a known artifact.
    """
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path} does not exist")
    if h5py.is_hdf5(path):
        with open_h5(path, "HDF5 artifact") as h5:
            fmt = h5.attrs.get("format")
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        if fmt == "nidtools.frames":
            return describe_frames(path)
        if fmt == "nidtools.masks":
            return describe_masks(path)
        raise ArtifactError(f"{path} is an HDF5 file but not a nidtools artifact (format {fmt!r})")
    suffix = path.suffix.lower()
    if suffix == ".pt":
        return describe_checkpoint(path)
    if suffix in (".ply", ".obj", ".glb", ".off", ".stl"):
        return describe_mesh(path)
    if suffix == ".txt":
        return describe_trajectory(path)
    raise ArtifactError(
        f"{path}: not a known nidtools artifact (frames .h5, checkpoint .pt, trajectory .txt, "
        "mesh .ply)"
    )


def stored_config(path: Path) -> str:
    """The resolved config YAML stored in an artifact."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path} does not exist")
    if h5py.is_hdf5(path):
        with open_h5(path, "HDF5 artifact") as h5:
            text = h5.attrs.get("config_yaml")
        if text is not None:
            return text.decode() if isinstance(text, bytes) else str(text)
    if path.suffix.lower() == ".pt":
        from nidtools.slam.checkpoint import load_checkpoint

        return load_checkpoint(path)["config_yaml"]
    raise ArtifactError(f"{path} stores no config")
