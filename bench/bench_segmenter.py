"""Benchmark the YOLO segmenter: the quantized model as shipped vs. rewritten to float Conv.

    python bench/bench_segmenter.py [--model M] [--dataset D] [--frames 30]

Prints the median milliseconds per frame of the network alone and of the whole
segmenter call (letterbox, network, NMS, masks), and the speed-up; also the IoU
between the two variants' masks, to show that the rewrite keeps the output.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import FR1_RPY_200, SHARED_MODEL

DEFAULT_DATA = FR1_RPY_200
DEFAULT_MODEL = SHARED_MODEL


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--dataset", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--threads", type=int, default=0, help="onnxruntime threads (0 = all cores)")
    args = ap.parse_args()
    if not args.model.exists() or not args.dataset.exists():
        sys.exit("this benchmark needs ../shared (model and data)")

    from nidtools.config import DatasetConfig
    from nidtools.datasets import open_sequence
    from nidtools.preprocess.yolo import YoloConfig, YoloSegmenter, letterbox

    seq = open_sequence(args.dataset, DatasetConfig(end=args.frames))
    images = [f.color_rgb for f in seq]
    results = {}
    masks = {}
    for label, dequantize in (
        ("as shipped (ConvInteger)", False),
        ("rewritten (float Conv)", True),
    ):
        t0 = time.perf_counter()
        seg = YoloSegmenter(args.model, YoloConfig(dequantize=dequantize, threads=args.threads))
        load_s = time.perf_counter() - t0
        blob, _ = letterbox(images[0], seg.input_hw)
        for _ in range(3):  # warm-up
            seg._session.run(None, {seg._input_name: blob})
        net, full, out = [], [], []
        for img in images:
            blob, _ = letterbox(img, seg.input_hw)
            t = time.perf_counter()
            seg._session.run(None, {seg._input_name: blob})
            net.append(time.perf_counter() - t)
            t = time.perf_counter()
            out.append(seg(img).mask)
            full.append(time.perf_counter() - t)
        results[label] = (1000 * np.median(net), 1000 * np.median(full), load_s, seg.n_dequantized)
        masks[label] = out
    print(f"{len(images)} frames of {args.dataset.name}, model {args.model.name}")
    print(f"{'variant':<26} {'network ms':>10} {'segmenter ms':>12} {'load s':>7} {'rewritten':>9}")
    for label, (n, f, load, k) in results.items():
        print(f"{label:<26} {n:>10.1f} {f:>12.1f} {load:>7.2f} {k:>9}")
    (n0, f0, _, _), (n1, f1, _, _) = results.values()
    a, b = masks.values()
    ious = [
        (x & y).sum() / max((x | y).sum(), 1) for x, y in zip(a, b, strict=True) if (x | y).any()
    ]
    print(
        f"speed-up: network {n0 / n1:.2f}x, segmenter {f0 / f1:.2f}x; "
        f"mask IoU shipped vs rewritten: mean {np.mean(ious) if ious else float('nan'):.3f} "
        f"over {len(ious)} frames with masks"
    )


if __name__ == "__main__":
    main()
