"""Replica in the NICE-SLAM layout.

``results/frame%06d.jpg`` and ``results/depth%06d.png`` (uint16), ``traj.txt`` with
one row-major 4x4 camera-to-world pose per line (line i = frame i), and
``cam_params.json`` (in the scene folder or its parent) with the intrinsics and the
depth scale. Replica has no timestamps: a frame's timestamp is its number.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from nidtools.camera import PinholeCamera, camera_from_config, camera_preset
from nidtools.config import DatasetConfig
from nidtools.datasets.base import DatasetLayout, FrameRecord, RGBDSequence, select
from nidtools.errors import DatasetError
from nidtools.trajectory import read_matrix_trajectory

REPLICA_DEPTH_SCALE = 6553.5


def _cam_params(root: Path) -> dict | None:
    for candidate in (root / "cam_params.json", root.parent / "cam_params.json"):
        if candidate.is_file():
            try:
                return json.loads(candidate.read_text())["camera"]
            except (OSError, ValueError, KeyError, TypeError):
                raise DatasetError(f"{candidate} is not a Replica cam_params.json") from None
    return None


def open_replica(root: Path, cfg: DatasetConfig) -> RGBDSequence:
    root = Path(root)
    results = root / "results"
    colors = sorted(results.glob("frame*.jpg")) or sorted(results.glob("frame*.png"))
    if not colors:
        raise DatasetError(f"{results} holds no frame*.jpg colour images")
    params = _cam_params(root)
    if cfg.intrinsics is not None:
        explicit = camera_from_config(cfg)
        assert explicit is not None  # dataset.intrinsics is set: camera_from_config builds it
        camera, source = explicit, "dataset.intrinsics"
    elif params is not None and cfg.camera in ("auto", "replica"):
        camera = PinholeCamera(
            int(params["w"]),
            int(params["h"]),
            float(params["fx"]),
            float(params["fy"]),
            float(params["cx"]),
            float(params["cy"]),
        )
        source = "cam_params.json"
    else:
        camera = camera_preset("replica" if cfg.camera == "auto" else cfg.camera)
        source = "preset replica" if cfg.camera == "auto" else f"dataset.camera: {cfg.camera}"
    depth_scale = cfg.depth_scale or float((params or {}).get("scale", REPLICA_DEPTH_SCALE))
    poses = (
        read_matrix_trajectory(root / "traj.txt", "Replica traj.txt")
        if (root / "traj.txt").is_file()
        else None
    )
    records = []
    for color in colors:
        m = re.search(r"(\d+)$", color.stem)
        if m is None:
            raise DatasetError(f"cannot read a frame number from {color.name}")
        number = int(m.group(1))
        depth = results / f"depth{m.group(1)}.png"
        if not depth.is_file():
            raise DatasetError(f"Replica frame {color.name} has no depth image {depth.name}")
        pose = poses[number] if poses is not None and number < len(poses) else None
        records.append(FrameRecord(float(number), color, depth, pose, color.stem))
    records = select(records, cfg.start, cfg.end, cfg.stride)
    return RGBDSequence(
        root, "replica", records, camera, depth_scale, cfg.undistort, camera_source=source
    )


LAYOUT = DatasetLayout(
    name="replica",
    matches=lambda root: (root / "results").is_dir() and any((root / "results").glob("frame*")),
    open=open_replica,
    expected="results/frame*.jpg (Replica)",
    preset=lambda root: "replica",
)
