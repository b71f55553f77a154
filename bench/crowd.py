"""A crowd on a real recording: people cut from TUM fr3/walking_xyz pasted, walking,
into the frames of a static TUM sequence (real sensor, real ground truth).

    python bench/crowd.py ../shared/data/tum/rgbd_dataset_freiburg1_rpy_first200 OUT_DIR
    python bench/crowd.py SRC OUT_DIR --people 3 --scale 1.3 1.7 --seed 1

The people are the two of the first fr3/walking_xyz frame of ``../shared`` (cut out by
its Mask R-CNN masks, with their measured depth and its holes), scaled up to stand
nearer (depth divided by the same factor) and moved back and forth across the view on
smooth paths, in front of whatever the static frame saw (a per-pixel depth test). With
the defaults they cover 30-65% of many frames, as in the Bonn RGB-D Dynamic ``crowd``
recording. The output is a TUM folder (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``
of the source, the same timestamps), with the pasted people's masks in ``masks/``
(``nid preprocess --segmenter masks``); the YOLO model finds them as people, as it
would real ones. A stand-in for a real crowd where none is at hand, not a substitute:
the people do not interact with the light or the sensor as real ones do.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import TUM
from nidtools.association import associate_greedy
from nidtools.datasets.tum import read_file_list

SOURCE = TUM / "rgbd_dataset_freiburg3_walking_xyz_3frames"
SOURCE_FRAME = "1341846313.592026"
SOURCE_DEPTH = "1341846313.592088"
DEPTH_SCALE = 5000.0


@dataclass
class Cutout:
    """One person: colour (h, w, 3) uint8 BGR, depth (h, w) metres (0 = hole), mask (h, w)."""

    bgr: np.ndarray
    depth_m: np.ndarray
    mask: np.ndarray


def cutouts() -> list[Cutout]:
    """The people of the source frame, largest first, cropped to their boxes."""
    bgr = cv2.imread(str(SOURCE / "rgb" / f"{SOURCE_FRAME}.png"))
    depth = cv2.imread(str(SOURCE / "depth" / f"{SOURCE_DEPTH}.png"), -1) / DEPTH_SCALE
    people = cv2.imread(str(SOURCE / "maskrcnn_masks" / f"{SOURCE_FRAME}.png"), -1) == 0
    _, labels, stats, _ = cv2.connectedComponentsWithStats(people.astype(np.uint8))
    out = []
    for i in np.argsort(-stats[1:, cv2.CC_STAT_AREA])[:2] + 1:
        x, y, w, h = stats[i, :4]
        m = labels[y : y + h, x : x + w] == i
        out.append(Cutout(bgr[y : y + h, x : x + w], depth[y : y + h, x : x + w], m))
    return out


def paste(
    bgr: np.ndarray, depth_m: np.ndarray, person: Cutout, scale: float, centre_x: float
) -> np.ndarray:
    """Paste ``person`` scaled by ``scale`` (nearer by the same factor), standing on the
    image's bottom edge at column ``centre_x``; in place. Returns its (H, W) mask."""
    H, W = depth_m.shape
    h, w = person.mask.shape
    sh, sw = round(h * scale), round(w * scale)
    big = cv2.resize(person.bgr, (sw, sh), interpolation=cv2.INTER_LINEAR)
    zbig = cv2.resize(person.depth_m, (sw, sh), interpolation=cv2.INTER_NEAREST) / scale
    mbig = cv2.resize(person.mask.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST)
    x0, y0 = round(centre_x - sw / 2), H - sh + sh // 8  # feet below the frame
    ys, xs = slice(max(y0, 0), min(y0 + sh, H)), slice(max(x0, 0), min(x0 + sw, W))
    cy, cx = slice(ys.start - y0, ys.stop - y0), slice(xs.start - x0, xs.stop - x0)
    m = mbig[cy, cx] > 0
    z, bg = zbig[cy, cx], depth_m[ys, xs]
    # In front of the static scene where both have depth; its holes stay holes.
    front = m & ((z <= 0) | (bg <= 0) | (z < bg))
    bgr[ys, xs][front] = big[cy, cx][front]
    depth_m[ys, xs][front] = z[front]
    full = np.zeros((H, W), bool)
    full[ys, xs] = front
    return full


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("src", type=Path, help="a static TUM sequence folder")
    ap.add_argument("out", type=Path)
    ap.add_argument("--people", type=int, default=3)
    ap.add_argument("--scale", type=float, nargs=2, default=(1.3, 1.8), metavar=("MIN", "MAX"))
    ap.add_argument("--period-s", type=float, default=5.0, help="a walk across and back")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    people = cutouts()
    rgb_s, rgb_files = read_file_list(args.src / "rgb.txt")
    depth_s, depth_files = read_file_list(args.src / "depth.txt")
    ia, ib = associate_greedy(rgb_s, depth_s, 0.02)
    out = args.out
    for sub in ("rgb", "depth", "masks"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    shutil.copy(args.src / "groundtruth.txt", out / "groundtruth.txt")
    walkers = [
        (
            people[i % len(people)],
            rng.uniform(*args.scale),
            rng.uniform(0, 2 * np.pi),
            args.period_s * rng.uniform(0.7, 1.3),
        )
        for i in range(args.people)
    ]
    t0 = rgb_s[ia[0]]
    rgb_lines, depth_lines, cover = [], [], []
    for a, b in zip(ia, ib, strict=True):
        bgr = cv2.imread(str(args.src / rgb_files[a]))
        depth = cv2.imread(str(args.src / depth_files[b]), -1) / DEPTH_SCALE
        W = bgr.shape[1]
        mask = np.zeros(depth.shape, bool)
        for person, scale, phase, period in walkers:
            x = W / 2 + 0.55 * W * np.sin(2 * np.pi * (rgb_s[a] - t0) / period + phase)
            mask |= paste(bgr, depth, person, scale, x)
        name = f"{rgb_s[a]:.6f}"
        cv2.imwrite(str(out / "rgb" / f"{name}.png"), bgr)
        cv2.imwrite(
            str(out / "depth" / f"{name}.png"), np.round(depth * DEPTH_SCALE).astype(np.uint16)
        )
        cv2.imwrite(str(out / "masks" / f"{name}.png"), mask.astype(np.uint8) * 255)
        rgb_lines.append(f"{name} rgb/{name}.png")
        depth_lines.append(f"{rgb_s[a] + 1e-4:.6f} depth/{name}.png")
        cover.append(mask.mean())
    (out / "rgb.txt").write_text("# colour with pasted people\n" + "\n".join(rgb_lines) + "\n")
    (out / "depth.txt").write_text("# depth with pasted people\n" + "\n".join(depth_lines) + "\n")
    c = np.array(cover)
    print(
        f"{len(c)} frames in {out}: people on {100 * c.mean():.0f}% of the view on average, "
        f"30%+ in {100 * (c >= 0.3).mean():.0f}% of the frames, at most {100 * c.max():.0f}%"
    )


if __name__ == "__main__":
    main()
