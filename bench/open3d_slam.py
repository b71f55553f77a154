"""Open3D's dense RGB-D SLAM (``open3d.t.pipelines.slam``), run as its own example runs it.

The baseline of ``bench/bench_baselines.py``: frame-to-model tracking against a TSDF
raycast, as in Open3D's ``examples/python/t_reconstruction_system/dense_slam.py``
(voxel 0.01 m, 16^3 blocks, depth scale 5000, depth max 4 m, tracking depth
difference 0.07 m, truncation 8 voxels), fed the raw files of a TUM-layout folder
(distortion ignored, as that example does) with the folder's pinhole intrinsics,
starting from the identity. Frames are the ones ``nid preprocess`` pairs (nearest
timestamp within 0.02 s), so both systems see the same frames.

    python bench/open3d_slam.py DATASET_DIR OUT_TRAJ.txt [--json]

Open3D is a bench-only extra: ``pip install '.[bench]'`` (its wheel needs Debian's
``libusb-1.0-0``).
"""

from __future__ import annotations

import json
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nidtools.config import DatasetConfig
from nidtools.datasets import open_sequence
from nidtools.trajectory import format_tum_line


@dataclass(frozen=True)
class Open3DSettings:
    voxel_m: float = 0.01
    block_resolution: int = 16
    block_count: int = 40000
    depth_scale: float = 5000.0
    depth_min_m: float = 0.1
    depth_max_m: float = 4.0
    depth_diff_m: float = 0.07
    trunc_voxel_multiplier: float = 8.0


def import_open3d():
    """``open3d``, or exit with one line saying what to install."""
    try:
        import open3d
    except ImportError as exc:
        hint = (
            " (its wheel needs Debian's libusb-1.0-0: apt-get install libusb-1.0-0)"
            if "libusb" in str(exc)
            else ""
        )
        sys.exit(f"the Open3D baseline needs open3d: pip install '.[bench]'{hint}")
    return open3d


def run_open3d(dataset: Path, out_traj: Path, settings: Open3DSettings | None = None) -> dict:
    """Track a TUM-layout folder with Open3D's dense SLAM; write a TUM trajectory.

    Where Open3D's tracking fails ("Singular 6x6 linear system"), the example would stop;
    here the frame keeps the last pose and the run goes on (the failures are counted).

    Returns ``{"frames": N, "seconds": wall time of the SLAM loop (image reading
    included, Open3D's import not), "peak_rss_mb": the process's peak memory,
    "tracking_failures": frames whose tracking failed}``.
    """
    o3d = import_open3d()
    o3c = o3d.core
    s = settings or Open3DSettings()
    seq = open_sequence(Path(dataset), DatasetConfig(undistort=False))
    cam = seq.raw_camera
    depth_scale = seq.depth_scale or s.depth_scale
    intrinsic = o3c.Tensor([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]], o3c.Dtype.Float64)
    device = o3c.Device("CPU:0")
    records = seq.records
    t0 = time.perf_counter()
    T_frame_to_model = o3c.Tensor(np.identity(4))
    model = o3d.t.pipelines.slam.Model(
        s.voxel_m, s.block_resolution, s.block_count, T_frame_to_model, device
    )
    input_frame = o3d.t.pipelines.slam.Frame(cam.height, cam.width, intrinsic, device)
    raycast_frame = o3d.t.pipelines.slam.Frame(cam.height, cam.width, intrinsic, device)
    lines = []
    failures = 0
    for i, rec in enumerate(records):
        depth = o3d.t.io.read_image(str(rec.depth_path)).to(device)
        color = o3d.t.io.read_image(str(rec.color_path)).to(device)
        input_frame.set_data_from_image("depth", depth)
        input_frame.set_data_from_image("color", color)
        if i > 0:
            try:
                result = model.track_frame_to_model(
                    input_frame, raycast_frame, depth_scale, s.depth_max_m, s.depth_diff_m
                )
                T_frame_to_model = T_frame_to_model @ result.transformation
            except RuntimeError:  # "tracking failed": the example would stop here
                failures += 1  # keep the last pose and go on, as a user's loop would
        model.update_frame_pose(i, T_frame_to_model)
        model.integrate(input_frame, depth_scale, s.depth_max_m, s.trunc_voxel_multiplier)
        model.synthesize_model_frame(
            raycast_frame,
            depth_scale,
            s.depth_min_m,
            s.depth_max_m,
            s.trunc_voxel_multiplier,
            False,
        )
        lines.append(format_tum_line(rec.timestamp_s, T_frame_to_model.cpu().numpy()))
    seconds = time.perf_counter() - t0
    out_traj = Path(out_traj)
    out_traj.parent.mkdir(parents=True, exist_ok=True)
    out_traj.write_text("# Open3D dense SLAM (t.pipelines.slam)\n" + "\n".join(lines) + "\n")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "frames": len(records),
        "seconds": seconds,
        "peak_rss_mb": peak,
        "tracking_failures": failures,
    }


def main() -> None:
    args = [a for a in sys.argv[1:] if a != "--json"]
    if len(args) != 2:
        sys.exit(__doc__)
    res = run_open3d(Path(args[0]), Path(args[1]))
    if "--json" in sys.argv:
        print(json.dumps(res))
    else:
        print(
            f"{res['frames']} frames in {res['seconds']:.1f} s "
            f"({res['seconds'] / res['frames']:.3f} s/frame)"
        )


if __name__ == "__main__":
    main()
