"""A tiny RGB-D sequence in the TUM layout, with exact ground truth, for the tests.

The scene is analytic: a textured back wall at z = ``wall_m`` and a textured floor,
seen by a camera sliding sideways, with a box-shaped "person" in front of the wall
moving the other way. Depth is ray-plane intersection, so it is exact; the
person's mask is written to ``masks/`` (255 = person) and ``masks_zero/`` (0 =
person, the DynaSLAM convention).

Run as ``python -m tests.helpers.tiny_sequence OUT_DIR`` to write one.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

FX = FY = 120.0


def _texture(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Smooth colourful pattern of world-plane coordinates (metres) -> (..., 3) uint8."""
    r = 128 + 100 * np.sin(7.0 * u) * np.cos(5.0 * v)
    g = 128 + 100 * np.sin(3.0 * u + 11.0 * v)
    b = 128 + 80 * np.cos(13.0 * u - 4.0 * v)
    return np.stack([r, g, b], axis=-1).clip(0, 255).astype(np.uint8)


def render_frame(
    width: int,
    height: int,
    cam_x: float,
    person_x: float,
    wall_m: float = 3.0,
    floor_y: float = 1.0,
    person_z: float = 1.5,
    person_half_w: float = 0.25,
    person_top_y: float = -0.6,
):
    """(colour (H, W, 3) uint8 RGB, depth (H, W) float32 m, person mask (H, W) bool).

    Camera at (cam_x, 0, 0) looking down +z (OpenCV axes: y down, so the floor is y = +1).
    """
    cx, cy = (width - 1) / 2, (height - 1) / 2
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    dx, dy = (u - cx) / FX, (v - cy) / FY  # ray direction per unit z
    z_wall = np.full(u.shape, wall_m)
    with np.errstate(divide="ignore"):
        z_floor = np.where(dy > 1e-9, floor_y / np.where(dy > 1e-9, dy, 1), np.inf)
    z = np.minimum(z_wall, z_floor)
    on_floor = z_floor < z_wall
    X, Y = cam_x + dx * z, dy * z
    color = np.where(on_floor[..., None], _texture(X, z), _texture(X, Y))
    # The person: an axis-aligned slab at z = person_z.
    px, py = cam_x + dx * person_z, dy * person_z
    person = (
        (np.abs(px - person_x) < person_half_w)
        & (py > person_top_y)
        & (py < floor_y)
        & (person_z < z)
    )
    z = np.where(person, person_z, z)
    color = np.where(person[..., None], np.array([200, 60, 40], np.uint8), color)
    return color, z.astype(np.float32), person


def make_tiny_tum(
    root: Path,
    n_frames: int = 6,
    width: int = 160,
    height: int = 120,
    fps: float = 30.0,
    drop_depth: tuple[int, ...] = (),
) -> Path:
    """Write the sequence to ``root``; frames listed in ``drop_depth`` get no depth file.

    Returns ``root``. Intrinsics: ``FX``, ``FY``, principal point at the image centre.
    """
    root = Path(root)
    for sub in ("rgb", "depth", "masks", "masks_zero"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    rgb_lines, depth_lines, gt_lines = [], [], []
    for i in range(n_frames):
        t = 1000.0 + i / fps
        cam_x = 0.02 * i
        color, depth, person = render_frame(width, height, cam_x, 0.3 - 0.05 * i)
        name = f"{t:.6f}"
        cv2.imwrite(str(root / "rgb" / f"{name}.png"), color[:, :, ::-1])
        cv2.imwrite(str(root / "masks" / f"{name}.png"), person.astype(np.uint8) * 255)
        cv2.imwrite(str(root / "masks_zero" / f"{name}.png"), (~person).astype(np.uint8))
        rgb_lines.append(f"{name} rgb/{name}.png")
        if i not in drop_depth:
            td = t + 0.004
            cv2.imwrite(
                str(root / "depth" / f"{td:.6f}.png"), np.round(depth * 5000).astype(np.uint16)
            )
            depth_lines.append(f"{td:.6f} depth/{td:.6f}.png")
    for k in range(-2, int(n_frames * 100 / fps) + 3):  # ground truth at 100 Hz, camera x = 0.6 m/s
        t = 1000.0 + k / 100
        gt_lines.append(f"{t:.4f} {0.02 * fps * (t - 1000.0):.6f} 0 0 0 0 0 1")
    (root / "rgb.txt").write_text("# color images\n" + "\n".join(rgb_lines) + "\n")
    (root / "depth.txt").write_text("# depth maps\n" + "\n".join(depth_lines) + "\n")
    (root / "groundtruth.txt").write_text(
        "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(gt_lines) + "\n"
    )
    (root / "intrinsics.yaml").write_text(
        f"fx: {FX}\nfy: {FY}\ncx: {(width - 1) / 2}\ncy: {(height - 1) / 2}\n"
        f"width: {width}\nheight: {height}\ndepth_scale: 5000.0\n"
    )
    return root


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "tiny_sequence")
    make_tiny_tum(out)
    print(f"wrote a 6-frame TUM-layout sequence with person masks to {out}")
