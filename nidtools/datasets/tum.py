"""TUM RGB-D and Bonn RGB-D Dynamic (same layout).

``rgb.txt`` and ``depth.txt`` list ``timestamp path`` lines; colour and depth are
associated one-to-one by nearest timestamp within a tolerance, as the benchmark's
``associate.py`` does. ``groundtruth.txt`` (optional) is interpolated at each
colour timestamp. Intrinsics: see :func:`resolve_camera`. A colour frame without
depth is skipped, with one warning that counts them.
"""

from __future__ import annotations

import itertools
import logging
import re
from pathlib import Path

import numpy as np

from nidtools.association import associate_greedy
from nidtools.camera import CAMERA_PRESETS, PinholeCamera, camera_from_config, camera_preset
from nidtools.config import DatasetConfig
from nidtools.datasets.base import (
    DatasetLayout,
    FrameRecord,
    RGBDSequence,
    load_ground_truth,
    select,
)
from nidtools.errors import DatasetError
from nidtools.geometry import interpolate_poses

log = logging.getLogger(__name__)

TUM_DEPTH_SCALE = 5000.0


def read_file_list(path: Path) -> tuple[np.ndarray, list[str]]:
    """Timestamps (N,) and relative paths of a TUM ``rgb.txt`` / ``depth.txt``."""
    stamps, files = [], []
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise DatasetError(f"cannot read {path}: {exc.strerror}") from None
    for lineno, line in enumerate(lines, 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        try:
            stamps.append(float(parts[0]))
        except ValueError:
            raise DatasetError(f"{path}, line {lineno}: {parts[0]!r} is not a timestamp") from None
        if len(parts) < 2:
            raise DatasetError(f"{path}, line {lineno}: no file name after the timestamp")
        files.append(parts[1])
    ts = np.asarray(stamps, dtype=np.float64)
    # Rows in time order, each once: frames must come in order, and a row listed twice
    # is one frame, not a second one without depth.
    order = np.argsort(ts, kind="stable")
    if np.any(np.diff(order) < 0):
        log.warning("%s lists its rows out of time order; they are read sorted", path)
    rows = [(ts[k], files[k]) for k in order]
    unique = [r for j, r in enumerate(rows) if j == 0 or r != rows[j - 1]]
    if len(unique) < len(rows):
        log.warning("%s lists %d rows twice; each is read once", path, len(rows) - len(unique))
    clash = [a for a, b in itertools.pairwise(unique) if a[0] == b[0]]
    if clash:
        raise DatasetError(
            f"{path} lists timestamp {clash[0][0]:.6f} for two different files "
            f"({clash[0][1]} and another)"
        )
    return np.array([r[0] for r in unique], dtype=np.float64), [r[1] for r in unique]


def _camera_in(name: str) -> str | None:
    """``freiburg1/2/3`` or ``bonn`` named in a folder or file name, or None."""
    name = name.lower()
    if m := re.search(r"freiburg([123])|(?:^|[^a-z0-9])fr([123])(?:[^0-9]|$)", name):
        return f"freiburg{m.group(1) or m.group(2)}"
    return "bonn" if "bonn" in name else None


def camera_from_name(root: Path) -> tuple[str, str] | None:
    """(``freiburg1/2/3`` or ``bonn``, the folder name that said so) from the folder's
    name or its two parents'."""
    for part in (root.resolve().name, *[p.name for p in root.resolve().parents][:2]):
        if found := _camera_in(part):
            return found, part
    return None


def camera_from_headers(root: Path) -> tuple[str, str] | None:
    """(camera, what said so) from the recording's own files: TUM writes the bag it
    came from into the header of ``rgb.txt``, ``depth.txt`` and ``groundtruth.txt``
    (``# file: 'rgbd_dataset_freiburg1_xyz.bag'``); Bonn writes none."""
    for list_name in ("rgb.txt", "depth.txt", "groundtruth.txt"):
        try:
            with open(root / list_name, errors="replace") as f:
                head = [f.readline() for _ in range(4)]
        except OSError:
            continue
        for line in head:
            if m := re.match(r"#\s*file:\s*'?([^'\s]+)", line):
                found = _camera_in(m.group(1))
                if found:
                    return found, f"{list_name} names {m.group(1)}"
    return None


def resolve_camera(root: Path, cfg: DatasetConfig) -> tuple[PinholeCamera, str]:
    """(intrinsics, where they came from), first found of: ``dataset.intrinsics``; the
    preset ``dataset.camera``; an ``intrinsics.yaml`` in the folder (as in the folder
    layout); the camera the recording's own lists name (:func:`camera_from_headers`);
    the preset named by the folder (``freiburg1/2/3``, ``bonn``).

    The lists' header beats the folder's name: a user's folder name can be wrong (fr1
    frames in a folder named ``fr3_walking_xyz`` were read with fr3 intrinsics and no
    undistortion, ATE 1.75 -> 2.00 cm), the bag name TUM wrote cannot. When the two
    disagree, a warning says so and which was used.
    """
    if cfg.intrinsics is not None:
        return camera_from_config(cfg), "dataset.intrinsics"  # type: ignore[return-value]
    if cfg.camera != "auto":
        return camera_preset(cfg.camera), f"dataset.camera: {cfg.camera}"
    if (root / "intrinsics.yaml").is_file():
        from nidtools.datasets.folder import read_intrinsics_yaml

        return read_intrinsics_yaml(root / "intrinsics.yaml")[0], str(root / "intrinsics.yaml")
    by_name = camera_from_name(root)
    by_header = camera_from_headers(root)
    if by_header is not None:
        camera, why = by_header
        if by_name is not None and by_name[0] != camera:
            log.warning(
                "the folder name %r says %s but %s: using %s (set dataset.camera to choose)",
                by_name[1],
                by_name[0],
                why,
                camera,
            )
        return CAMERA_PRESETS[camera], f"preset {camera}: {why}"
    if by_name is None:
        raise DatasetError(
            f"cannot tell the camera from the folder name {root.name!r}: set dataset.camera "
            f"({', '.join(CAMERA_PRESETS)}), dataset.intrinsics, or add an intrinsics.yaml"
        )
    camera, folder = by_name
    return CAMERA_PRESETS[camera], f"preset {camera}: the folder name {folder!r}"


def open_tum(root: Path, cfg: DatasetConfig) -> RGBDSequence:
    root = Path(root)
    rgb_list, depth_list = root / "rgb.txt", root / "depth.txt"
    if not depth_list.is_file():
        raise DatasetError(f"{root} has rgb.txt but no depth.txt: the sequence has no depth frames")
    rgb_s, rgb_files = read_file_list(rgb_list)
    depth_s, depth_files = read_file_list(depth_list)
    if len(rgb_s) == 0:
        raise DatasetError(f"{rgb_list} lists no colour frames")
    ia, ib = associate_greedy(rgb_s, depth_s, cfg.association_tolerance_s)
    skipped = len(rgb_s) - len(ia)
    if skipped:
        log.warning(
            "skipped %d of %d colour frames with no depth frame within %.3g s",
            skipped,
            len(rgb_s),
            cfg.association_tolerance_s,
        )
    if len(ia) == 0:
        raise DatasetError(
            f"no colour frame in {root} has a depth frame within {cfg.association_tolerance_s} s"
        )
    poses: np.ndarray | None = None
    gt = None
    gt_path = root / "groundtruth.txt"
    if gt_path.is_file() and gt_path.stat().st_size > 0:
        try:
            gt = load_ground_truth(gt_path)
        except DatasetError as exc:
            if "holds no poses" not in str(exc):
                raise
            gt = None
        if gt is not None:
            poses, valid = interpolate_poses(
                gt.timestamps_s, gt.T_world_cam, rgb_s[ia], cfg.gt_tolerance_s
            )
            if not valid.all():
                log.info("%d of %d frames have no ground-truth pose", int((~valid).sum()), len(ia))
    records = [
        FrameRecord(
            timestamp_s=float(rgb_s[a]),
            color_path=root / rgb_files[a],
            depth_path=root / depth_files[b],
            T_world_cam=None if poses is None or not np.isfinite(poses[k]).all() else poses[k],
            name=Path(rgb_files[a]).stem,
        )
        for k, (a, b) in enumerate(zip(ia, ib, strict=True))
    ]
    records = select(records, cfg.start, cfg.end, cfg.stride)
    camera, camera_source = resolve_camera(root, cfg)
    return RGBDSequence(
        root,
        "tum",
        records,
        camera,
        cfg.depth_scale or TUM_DEPTH_SCALE,
        cfg.undistort,
        skipped,
        None if gt is None else (float(gt.timestamps_s[0]), float(gt.timestamps_s[-1])),
        cfg.gt_tolerance_s,
        None if gt is None else gt_path,
        camera_source=camera_source,
    )


def _preset(root: Path) -> str:
    found = camera_from_headers(Path(root)) or camera_from_name(Path(root))
    return "bonn" if found is not None and found[0] == "bonn" else "tum"


LAYOUT = DatasetLayout(
    name="tum",
    matches=lambda root: (root / "rgb.txt").is_file(),
    open=open_tum,
    expected="rgb.txt + depth.txt (TUM/Bonn)",
    preset=_preset,
)
