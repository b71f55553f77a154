"""Geometric motion masks against the movers a segmenter misses, on synthetic sequences.

    python bench/bench_motion.py                    # 120 frames at 320x240 each
    python bench/bench_motion.py --frames 200 --json out.json

On ``synth-walking`` (two people) and ``synth-objects`` (a person and a pushed box), each
run is ``nid preprocess`` + ``nid slam --save-masks`` as a user runs them, scored by
``nid evaluate`` (ATE) and by the IoU of the final dynamic mask against the generator's
masks (frames with a mover):

* (a) ground-truth masks (``--segmenter masks`` on ``masks/``), motion masks off: the
  reference;
* (b) no masks at all;
* (c) motion masks only (``--segmenter none``);
* (d) a segmenter degraded the way YOLO fails: people only (``masks_people/``, so the
  box is always missed) and no mask at all on 40% of the frames, without and (d+m) with
  motion masks.

Bars (issue 13): (c) and (d+m) within 1.3x of (a)'s ATE and IoU >= 0.6. On the static
room, motion masks must flag < 1% of the pixels and cost <= 10% more time (s/frame of
the same run with them off, measured back to back).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import Bars, add_check_option, nid
from nidtools.artifacts.masks import read_masks
from nidtools.datasets import open_sequence

DROP_SHARE = 0.4


def _degraded_masks(seq: Path, out: Path, seed: int = 0) -> Path:
    """People-only masks with 40% of the frames' masks dropped (empty)."""
    src = seq / "masks_people" if (seq / "masks_people").is_dir() else seq / "masks"
    out.mkdir(parents=True, exist_ok=True)
    files = sorted(src.glob("*.png"))
    drop = np.random.default_rng(seed).random(len(files)) < DROP_SHARE
    for f, d in zip(files, drop, strict=True):
        if d:
            cv2.imwrite(str(out / f.name), np.zeros_like(cv2.imread(str(f), 0)))
        else:
            shutil.copy(f, out / f.name)
    return out


def _iou(run: Path, seq: Path) -> tuple[float, float]:
    """(mean IoU on frames with a mover, mean flagged share) of run/masks.h5."""
    frames, codes = read_masks(run / "masks.h5")
    names = [r.color_path.stem for r in open_sequence(seq).records]
    ious, flagged = [], []
    for f, c in zip(frames, codes, strict=True):
        gt = cv2.imread(str(seq / "masks" / f"{names[f]}.png"), cv2.IMREAD_UNCHANGED) > 0
        m = c > 0
        flagged.append(m.mean())
        if gt.any():
            ious.append((m & gt).sum() / max((m | gt).sum(), 1))
    return (float(np.mean(ious)) if ious else float("nan")), float(np.mean(flagged))


def _run(pre: Path, seq: Path, out: Path, motion: bool) -> dict:
    t0 = time.perf_counter()
    nid("slam", pre / "frames.h5", "-o", out, "--overwrite", "--save-masks", "-q",
        "--set", f"slam.motion.enabled={'true' if motion else 'false'}")  # fmt: skip
    seconds = time.perf_counter() - t0
    nid("evaluate", out / "traj.txt", "--gt", seq / "groundtruth.txt", "-o", out / "m.json", "-q")
    ate = json.loads((out / "m.json").read_text())["trajectories"][0]["ate"]["trans_m"]["rmse"]
    iou, flagged = _iou(out, seq)
    return {"ate_cm": 100 * ate, "iou": iou, "flagged": flagged, "seconds": seconds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--json", type=Path)
    add_check_option(ap)
    args = ap.parse_args()
    bars = Bars()
    size = ["--frames", args.frames, "--width", args.width, "--height", args.height]
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="nid-motion-") as tmp:
        work = Path(tmp)
        for preset in ("synth-walking", "synth-objects", "synth-static"):
            seq = work / preset
            nid("synth", seq, "--config", preset, *size, "-q")

            def pre(name, *seg, seq=seq, preset=preset):
                out = work / f"{preset}-pre-{name}"
                nid("preprocess", seq, "-o", out, "--config", "tum", *seg, "-q")
                return out

            rows = {}
            if preset == "synth-static":
                p = pre("none", "--segmenter", "none")
                # Back to back, twice each, for the time ratio.
                runs = [_run(p, seq, work / f"st-{m}-{k}", m) for k in range(2) for m in (0, 1)]
                off = [r for i, r in enumerate(runs) if i % 2 == 0]
                on = [r for i, r in enumerate(runs) if i % 2 == 1]
                rows["motion off"] = off[0]
                rows["motion on"] = on[0]
                t_off = sum(r["seconds"] for r in off)
                t_on = sum(r["seconds"] for r in on)
                rows["motion on"]["time_ratio"] = t_on / t_off
            else:
                gt = pre("gt", "--segmenter", "masks", "--masks-dir", seq / "masks")
                none = pre("none", "--segmenter", "none")
                bad = _degraded_masks(seq, work / f"{preset}-degraded")
                deg = pre("deg", "--segmenter", "masks", "--masks-dir", bad)
                rows["(a) ground-truth masks"] = _run(gt, seq, work / f"{preset}-a", False)
                rows["(b) no masks"] = _run(none, seq, work / f"{preset}-b", False)
                rows["(c) motion only"] = _run(none, seq, work / f"{preset}-c", True)
                rows["(d) degraded segmenter"] = _run(deg, seq, work / f"{preset}-d", False)
                rows["(d+m) degraded + motion"] = _run(deg, seq, work / f"{preset}-dm", True)
                ref = rows["(a) ground-truth masks"]["ate_cm"]
                for r in rows.values():
                    r["ate_ratio"] = r["ate_cm"] / ref
            results[preset] = rows
            print(f"\n{preset} ({args.frames} frames {args.width}x{args.height})")
            print(f"{'case':28s} {'ATE cm':>8} {'x (a)':>6} {'IoU':>6} {'flagged':>8} {'s':>6}")
            for name, r in rows.items():
                ratio = f"{r['ate_ratio']:6.2f}" if "ate_ratio" in r else "      "
                extra = f"  time x{r['time_ratio']:.3f}" if "time_ratio" in r else ""
                print(
                    f"{name:28s} {r['ate_cm']:8.2f} {ratio} {r['iou']:6.3f} "
                    f"{100 * r['flagged']:7.2f}% {r['seconds']:6.1f}{extra}",
                    flush=True,
                )
    print("\nbars: (c) and (d+m) ATE <= 1.3x (a), IoU >= 0.6; static: flagged < 1%, time <= 1.10x")
    for preset, rows in results.items():
        if "motion on" in rows:
            bars.check(f"{preset} flagged", rows["motion on"]["flagged"], 0.01)
            bars.check(f"{preset} time ratio", rows["motion on"]["time_ratio"], 1.10)
        for case in ("(c) motion only", "(d+m) degraded + motion"):
            if case in rows:
                bars.check(f"{preset} {case} ATE x (a)", rows[case]["ate_ratio"], 1.3)
                bars.check(f"{preset} {case} IoU", rows[case]["iou"], 0.6, at_most=False)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    bars.finish(args.check)


if __name__ == "__main__":
    main()
