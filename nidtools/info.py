"""``nid info``: a human summary of any artifact or result file."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import yaml

from nidtools.artifacts.frames import open_h5
from nidtools.errors import ArtifactError


def _fmt_bytes(n: int) -> str:
    size: float = n  # scaled down by 1000 per unit
    for unit in ("B", "KB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.1f} {unit}" if unit != "B" else f"{size} B"
        size /= 1000
    return f"{size:.1f} GB"


def _gt_gaps(attrs) -> str:
    """Why frames lack a ground-truth pose, as preprocess recorded it."""
    why = []
    if attrs.get("gt_outside_range"):
        why.append(f"{attrs['gt_outside_range']} outside its time range")
    if attrs.get("gt_in_gaps"):
        span = attrs.get("gt_max_span_s")
        why.append(f"{attrs['gt_in_gaps']} in gaps between its samples over {span:g} s")
    return f" ({', '.join(why)})" if why else ""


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
            + (" (undistorted from the raw images)" if a.get("undistorted") else "")
            + (f"; {a['camera_source']}" if a.get("camera_source") else ""),
            f"source: {a.get('layout', '?')} dataset {a.get('dataset_dir', '?')}"
            + (
                f", {a['skipped_no_depth']} colour frames skipped for lack of depth"
                if a.get("skipped_no_depth")
                else ""
            ),
            f"ground truth: {int(r.has_gt.sum())} of {n} frames" + _gt_gaps(a),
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
            f"config: presets {', '.join(presets) or 'none'}; "
            f"`nid info --show-config {path}` prints it"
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
    from nidtools.artifacts.mesh_file import read_mesh

    mesh = read_mesh(path)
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
    from nidtools.slam.run.checkpoint import SlamCheckpoint

    ckpt = SlamCheckpoint(path)
    frames = ckpt.frames_path()
    lines = [
        f"{path}: {ckpt.format_line} ({_fmt_bytes(path.stat().st_size)})",
        f"frames: {len(ckpt.poses())} tracked, next frame {ckpt.next_frame}, "
        f"{ckpt.n_keyframes} keyframes; from "
        f"{frames if frames is not None else ckpt.stored_frames_path + ' (not found)'}",
    ]
    summary = ckpt.map_summary()
    if summary is not None:
        lines.append(summary)
    lines.append(f"config: `nid info --show-config {path}` prints it")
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


def describe_metrics(path: Path) -> list[str]:
    """Summary of a ``nid evaluate -o`` report (``metrics.json``)."""
    from nidtools.artifacts.base import check_format
    from nidtools.evaluate.report import REPORT_FORMAT, REPORT_VERSION

    doc = _read_json(path)
    check_format(path, doc.get("format"), doc.get("version"), REPORT_FORMAT, REPORT_VERSION)
    lines = [f"{path}: nid evaluate report v{doc['version']}, gt {doc.get('gt') or 'none'}"]
    for t in doc.get("trajectories") or []:
        ate, rpe, poses = t.get("ate", {}), t.get("rpe", {}), t.get("poses", {})
        lines.append(
            f"  {t.get('estimate')}: {poses.get('matched', '?')} poses matched, "
            f"ATE {100 * ate['trans_m']['rmse']:.3f} cm / {ate['rot_deg']['rmse']:.3f} deg, "
            f"RPE {100 * rpe['trans_m']['rmse']:.3f} cm / {rpe['rot_deg']['rmse']:.3f} deg "
            f"(rmse, {t.get('alignment', {}).get('mode', '?')} aligned)"
        )
    rec = doc.get("reconstruction")
    if rec:
        lines.append(
            f"  mesh: accuracy {rec['accuracy_cm']:.2f} cm, completion {rec['completion_cm']:.2f} "
            f"cm, completion ratio {rec['completion_ratio_pct']:.1f}%"
        )
    lines.append(f"config: `nid info --show-config {path}` prints it")
    return lines


def describe_log(path: Path) -> list[str]:
    """Summary of a ``nid slam`` ``log.jsonl``: frames, keyframes, masks, time."""
    from nidtools.artifacts.slam_log import last_run, parse_records
    from nidtools.evaluate.summary import wall_seconds_per_frame

    all_records = parse_records(_read_text(path))
    records: dict[int, dict] = {}
    resumed = []
    for rec in all_records:
        if "resumed_at_frame" in rec:
            resumed.append(int(rec["resumed_at_frame"]))
        elif "frame" in rec:
            records[int(rec["frame"])] = rec  # a resumed run redoes frames: the last counts
    if not records:
        raise ArtifactError(f"{path} holds no frame records of nid slam")
    recs = [records[k] for k in sorted(records)]
    skipped = Counter(r["skipped"] for r in recs if r.get("skipped"))
    kf = sum(1 for r in recs if r.get("keyframe"))
    dyn = [r.get("dynamic_share") or 0.0 for r in recs]
    mot = [r.get("motion_share") or 0.0 for r in recs]
    lines = [
        f"{path}: nid slam log, frames {recs[0]['frame']}-{recs[-1]['frame']} "
        f"({len(recs)} records, {kf} keyframes)"
        + (f", resumed at frame {', '.join(map(str, resumed))}" if resumed else "")
    ]
    if skipped:
        lines.append("  skipped: " + ", ".join(f"{n} ({why})" for why, n in skipped.items()))
    lost = [r for r in recs if r.get("lost")]
    if lost:
        kept = sum(1 for r in lost if not r.get("recovered"))
        why = Counter(str(r["lost"]).split(" ")[0] for r in lost)
        lines.append(
            f"  lost: {len(lost)} frames ({', '.join(f'{n} {w}' for w, n in why.most_common())})"
            f", {len(lost) - kept} recovered"
            + (f", {kept} kept the motion guess, unmapped" if kept else "")
        )
    lines.append(
        f"  dynamic: {100 * float(np.mean(dyn)):.2f}% of a frame on average, "
        f"{100 * float(np.mean(mot)):.2f}% found by motion masks only"
    )
    timing = wall_seconds_per_frame(all_records)
    if timing:
        lines.append(f"  time: {timing[1]:.3f} s per frame (wall)")
    run = last_run(all_records)
    if run is not None and run.get("peak_rss_mb"):
        mapping = run.get("mapping_peak_rss_mb") or 0
        lines.append(
            f"  memory: peak {run['peak_rss_mb']:.0f} MB"
            + (f" (+ {mapping:.0f} MB mapping process)" if mapping else "")
            + " in the last call"
        )
    return lines


def _read_text(path: Path) -> str:
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"cannot read {path}: {exc}") from None


def _read_json(path: Path) -> dict:
    try:
        doc = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ArtifactError(f"{path} is not a nidtools report")
    return doc


#: What a run folder holds, in the order the stages write it (``nid info RUN``).
RUN_FILES = (
    "frames.h5",
    "ckpt.pt",
    "traj.txt",
    "groundtruth.txt",
    "log.jsonl",
    "masks.h5",
    "inpainted.h5",
    "mesh.ply",
    "metrics.json",
)
_LINES_PER_FILE = 3


def describe_run(folder: Path) -> list[str]:
    """Summary of a run folder: each artifact in it (its first lines, named by file),
    recordings and other files, and the next command the folder is ready for."""
    from nidtools.errors import NidError

    folder = Path(folder)
    present = [name for name in RUN_FILES if (folder / name).is_file()]
    recordings = sorted(p.name for p in folder.glob("*.rrd") if p.is_file())
    others = sorted(
        p.name
        for p in folder.iterdir()
        if not p.name.startswith(".") and p.name not in present and p.name not in recordings
    )
    if not present and not recordings:
        raise ArtifactError(
            f"{folder} is a folder without nidtools artifacts (a run folder holds "
            f"{', '.join(RUN_FILES[:3])}, ...); give a file or a run folder"
        )
    lines = [f"{folder}: run folder with {', '.join(present + recordings)}"]
    for name in present:
        try:
            described = describe(folder / name)
        except NidError as exc:
            described = [f"{name}: cannot be read: {exc}"]
        first, *rest = described
        first = first.replace(str(folder / name), name, 1)
        lines.append(f"  {first}")
        lines += [f"    {ln.strip()}" for ln in rest[: _LINES_PER_FILE - 1]]
    for name in recordings:
        size = _fmt_bytes((folder / name).stat().st_size)
        lines.append(f"  {name}: rerun recording ({size}); `rerun {folder / name}` opens it")
    if others:
        lines.append(f"  other files: {', '.join(others)}")
    hint = _next_step(folder, set(present))
    if hint:
        lines.append(f"next: {hint}")
    return lines


def _next_step(folder: Path, present: set[str]) -> str | None:
    """The command the run folder is ready for, in the stages' order."""
    if "ckpt.pt" not in present:
        return f"nid slam {folder / 'frames.h5'}" if "frames.h5" in present else None
    if "mesh.ply" not in present:
        return f"nid extract-mesh {folder / 'ckpt.pt'}"
    if "metrics.json" not in present and {"traj.txt", "groundtruth.txt"} <= present:
        return (
            f"nid evaluate {folder / 'traj.txt'} --gt {folder / 'groundtruth.txt'} "
            f"-o {folder / 'metrics.json'}"
        )
    return None


def describe(path: Path) -> list[str]:
    """Summary lines of a nidtools artifact or result file, or of a run folder.

    Raises:
        ArtifactError: missing file, or one that is not a known artifact.
    """
    path = Path(path)
    if path.is_dir():
        return describe_run(path)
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
    if suffix == ".json":
        return describe_metrics(path)
    if suffix == ".jsonl":
        return describe_log(path)
    raise ArtifactError(
        f"{path}: not a known nidtools artifact (frames or masks .h5, checkpoint .pt, "
        "trajectory .txt, mesh .ply, metrics .json, slam log .jsonl)"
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
        from nidtools.slam.run.checkpoint import SlamCheckpoint

        return SlamCheckpoint(path).config_yaml
    if path.suffix.lower() == ".json":
        doc = _read_json(path)
        if isinstance(doc.get("config"), dict):
            return yaml.safe_dump(doc["config"], sort_keys=False)
    raise ArtifactError(f"{path} stores no config")
