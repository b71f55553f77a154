"""The trainers' formats, each from the same exported frames (poses camera-to-world in
``traj.txt``'s frame, OpenCV axes; intrinsics of the frames file's camera).

* nerfstudio ``transforms.json`` (its ``nerfstudio-data`` parser, read from its source and
  documentation: docs.nerf.studio "Data conventions"): OpenGL camera axes (x right, y up,
  z back), so ``transform_matrix = T_out_cam @ diag(1, -1, -1, 1)``; ``mask_path`` a
  one-channel image whose 0 pixels are ignored; ``depth_file_path`` a 16-bit PNG in
  millimetres (the parser's default ``depth_unit_scale_factor`` 1e-3), 0 = no depth;
  ``ply_file_path`` the points splatfacto starts from.
* COLMAP text model (``sparse/0``): ``cameras.txt`` (PINHOLE, or OPENCV with the frames'
  distortion), ``images.txt`` with world-to-camera rotation as ``QW QX QY QZ`` (Hamilton)
  and translation ``TX TY TZ`` (COLMAP's camera axes are OpenCV's), ``points3D.txt``
  (points without tracks: gsplat and 3DGS read positions and colours).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.geometry import invert_pose, quat_xyzw_from_rotmat

OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Right-multiplied to a camera-to-world pose: OpenCV camera axes -> OpenGL's."""
DEPTH_PNG_SCALE = 1000.0
"""Depth PNGs hold millimetres (uint16: up to 65.535 m)."""


def _distortion(camera: PinholeCamera) -> tuple[float, float, float, float]:
    """OpenCV (k1, k2, p1, p2) of the camera (k3 must be 0: both formats' OPENCV model
    has four coefficients)."""
    d = (*camera.distortion, 0.0, 0.0, 0.0, 0.0, 0.0)[:5]
    if abs(d[4]) > 0:
        raise ValueError("k3 is not 0: the OPENCV model has (k1, k2, p1, p2) only")
    return d[0], d[1], d[2], d[3]


def nerfstudio_transforms(
    camera: PinholeCamera,
    frames: list[tuple[str, np.ndarray]],
    ply_name: str | None,
) -> dict:
    """``transforms.json``'s content: shared intrinsics and one entry per frame (its
    file stem and ``T_out_cam``)."""
    k1, k2, p1, p2 = _distortion(camera)
    out: dict = {
        "camera_model": "OPENCV",
        "fl_x": camera.fx,
        "fl_y": camera.fy,
        "cx": camera.cx,
        "cy": camera.cy,
        "w": camera.width,
        "h": camera.height,
        "k1": k1,
        "k2": k2,
        "p1": p1,
        "p2": p2,
        "frames": [
            {
                "file_path": f"images/{name}.png",
                "transform_matrix": (T_out_cam @ OPENGL_FROM_OPENCV).tolist(),
                "mask_path": f"masks/{name}.png",
                "depth_file_path": f"depth/{name}.png",
            }
            for name, T_out_cam in frames
        ],
    }
    if ply_name is not None:
        out["ply_file_path"] = ply_name
    return out


def write_nerfstudio(path: Path, transforms: dict) -> None:
    path.write_text(json.dumps(transforms, indent=2) + "\n")


def colmap_camera_line(camera: PinholeCamera) -> str:
    """``cameras.txt``'s line of camera 1 (full float precision)."""
    params = [camera.fx, camera.fy, camera.cx, camera.cy]
    model = "PINHOLE"
    if camera.is_distorted:
        model, params = "OPENCV", [*params, *_distortion(camera)]
    return f"1 {model} {camera.width} {camera.height} " + " ".join(repr(float(v)) for v in params)


def colmap_image_lines(image_id: int, name: str, T_out_cam: np.ndarray) -> list[str]:
    """``images.txt``'s two lines of an image: its world-to-camera pose, then its (here
    empty) 2D points."""
    T_cam_out = invert_pose(T_out_cam)
    x, y, z, w = quat_xyzw_from_rotmat(T_cam_out[:3, :3])  # w >= 0, as COLMAP writes
    t = T_cam_out[:3, 3]
    q_t = " ".join(repr(float(v)) for v in (w, x, y, z, *t))
    return [f"{image_id} {q_t} 1 {name}.png", ""]


def write_colmap(
    folder: Path,
    camera: PinholeCamera,
    frames: list[tuple[str, np.ndarray]],
    points: np.ndarray,
    colors: np.ndarray,
) -> None:
    """``folder/{cameras,images,points3D}.txt``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        f"# Number of cameras: 1\n{colmap_camera_line(camera)}\n"
    )
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(frames)}, mean observations per image: 0",
    ]
    for k, (name, T_out_cam) in enumerate(frames, start=1):
        lines += colmap_image_lines(k, name, T_out_cam)
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    rows = [
        f"{k} {p[0]!r} {p[1]!r} {p[2]!r} {c[0]} {c[1]} {c[2]} 0"
        for k, (p, c) in enumerate(zip(points.tolist(), colors.tolist(), strict=True), start=1)
    ]
    (folder / "points3D.txt").write_text(
        "# 3D point list with one line of data per point:\n"
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
        f"# Number of points: {len(rows)}, mean track length: 0\n" + "".join(r + "\n" for r in rows)
    )


def write_ply(path: Path, points: np.ndarray, colors: np.ndarray) -> None:
    """A binary little-endian PLY of (N, 3) float points (as float32) and uint8 colours."""
    rows = np.empty(len(points), [("p", "<f4", 3), ("c", "u1", 3)])
    rows["p"], rows["c"] = points, colors
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    path.write_bytes(header.encode() + rows.tobytes())
