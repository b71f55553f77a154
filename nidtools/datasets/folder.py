"""A plain folder for a user's own camera.

::

    my_sequence/
      intrinsics.yaml    fx, fy, cx, cy, width, height, depth_scale (units per metre),
                         optional distortion [k1, k2, p1, p2, k3] and fps (default 30)
      rgb/               colour images (PNG or JPEG), sorted by name
      depth/             16-bit depth PNGs with the same file stems
      timestamps.txt     optional: one timestamp (s) per colour image, in order
      poses.txt          optional: TUM-format ground truth (timestamp tx ty tz qx qy qz qw)

Timestamps come from ``timestamps.txt``, else from the file stems when they are
numbers, else from the frame number divided by ``fps``. A colour image without a
depth image of the same stem is skipped with one warning.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import yaml

from nidtools.camera import PinholeCamera, camera_from_config
from nidtools.config import DatasetConfig
from nidtools.datasets.base import (
    DatasetLayout,
    FrameRecord,
    RGBDSequence,
    load_ground_truth,
    select,
)
from nidtools.errors import ConfigError, DatasetError
from nidtools.geometry import interpolate_poses

log = logging.getLogger(__name__)

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def read_intrinsics_yaml(path: Path) -> tuple[PinholeCamera, float | None, float]:
    """(camera, depth_scale or None, fps) from a folder's ``intrinsics.yaml``."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise DatasetError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path} must be a mapping with fx, fy, cx, cy, width, height")
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in data]
    if missing:
        raise DatasetError(f"{path} lacks {', '.join(missing)}")
    try:
        camera = PinholeCamera.from_dict({**data, "distortion": data.get("distortion") or ()})
    except ConfigError as exc:
        raise DatasetError(f"{path}: {exc}") from None
    try:
        scale = float(data["depth_scale"]) if data.get("depth_scale") is not None else None
        fps = float(data.get("fps", 30.0))
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: malformed value ({exc})") from None
    return camera, scale, fps


def open_folder(root: Path, cfg: DatasetConfig) -> RGBDSequence:
    root = Path(root)
    camera, scale, fps = read_intrinsics_yaml(root / "intrinsics.yaml")
    explicit = camera_from_config(cfg)
    source = str(root / "intrinsics.yaml")
    if explicit is not None:
        camera = explicit
        source = (
            "dataset.intrinsics" if cfg.intrinsics is not None else f"dataset.camera: {cfg.camera}"
        )
    depth_scale = cfg.depth_scale or scale
    if depth_scale is None:
        raise DatasetError(
            f"{root / 'intrinsics.yaml'} gives no depth_scale; set dataset.depth_scale"
        )
    colors = sorted(p for p in (root / "rgb").iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    if not colors:
        raise DatasetError(f"{root / 'rgb'} holds no colour images")
    depth_by_stem = {p.stem: p for p in (root / "depth").iterdir() if p.suffix.lower() == ".png"}
    if (root / "timestamps.txt").is_file():
        stamps = np.loadtxt(root / "timestamps.txt", ndmin=1, comments="#")
        if len(stamps) != len(colors):
            raise DatasetError(
                f"{root / 'timestamps.txt'} has {len(stamps)} entries for "
                f"{len(colors)} colour images"
            )
    else:
        try:
            stamps = np.array([float(p.stem) for p in colors])
        except ValueError:
            stamps = np.arange(len(colors)) / fps
    keep = [k for k, p in enumerate(colors) if p.stem in depth_by_stem]
    skipped = len(colors) - len(keep)
    if skipped:
        log.warning(
            "skipped %d of %d colour frames with no depth image of the same name",
            skipped,
            len(colors),
        )
    if not keep:
        raise DatasetError(
            f"no colour image in {root / 'rgb'} has a depth image in {root / 'depth'}"
        )
    poses, gt = None, None
    if (root / "poses.txt").is_file():
        gt = load_ground_truth(root / "poses.txt", "poses")
        poses, _ = interpolate_poses(
            gt.timestamps_s, gt.T_world_cam, stamps[keep], cfg.gt_tolerance_s
        )
    records = [
        FrameRecord(
            float(stamps[k]),
            colors[k],
            depth_by_stem[colors[k].stem],
            None if poses is None or not np.isfinite(poses[j]).all() else poses[j],
            colors[k].stem,
        )
        for j, k in enumerate(keep)
    ]
    records = select(records, cfg.start, cfg.end, cfg.stride)
    gt_range = None if gt is None else (float(gt.timestamps_s[0]), float(gt.timestamps_s[-1]))
    return RGBDSequence(
        root,
        "folder",
        records,
        camera,
        depth_scale,
        cfg.undistort,
        skipped,
        gt_range,
        cfg.gt_tolerance_s,
        None if gt is None else root / "poses.txt",
        camera_source=source,
    )


LAYOUT = DatasetLayout(
    name="folder",
    matches=lambda root: (
        (root / "intrinsics.yaml").is_file()
        and (root / "rgb").is_dir()
        and (root / "depth").is_dir()
    ),
    open=open_folder,
    expected="rgb/ + depth/ + intrinsics.yaml (folder)",
)
