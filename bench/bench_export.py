"""Benchmark ``nid export`` on a real crowd: its time, and whether a trainer would learn
people, counted by the YOLO model on the exported images.

    python bench/bench_export.py RUN_DIR                 # a nid slam run folder
    python bench/bench_export.py RUN_DIR --frames all    # every tracked frame

For each image source (the original images, and inpainting's repairs where the run saved
``inpainted.h5``, ``nid slam --save-inpainted``) the run is exported to nerfstudio's
format, timed, and each exported image segmented for people with the shared YOLO model.
A *leaked* pixel is one the model calls a person that the export's mask leaves for the
trainer to learn from. Bars: the export under 10 s, and leaked pixels under 0.5% of
every image.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import SHARED_MODEL, Bars, add_check_option
from nidtools.config import resolve_config
from nidtools.export import export_run
from nidtools.preprocess.yolo import YoloConfig, YoloSegmenter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="a nid slam run folder")
    ap.add_argument("--model", type=Path, default=SHARED_MODEL, help="YOLO-seg ONNX model")
    ap.add_argument("--frames", default="keyframes", choices=["keyframes", "every", "all"])
    add_check_option(ap)
    args = ap.parse_args()
    yolo = YoloSegmenter(args.model, YoloConfig(dynamic_classes=["person"]))
    sources = ["original"] + (["inpainted"] if (args.run / "inpainted.h5").is_file() else [])
    bars = Bars()
    print("images      frames  export s  ignored %  leaked % mean  max  (of each image)")
    for images in sources:
        with tempfile.TemporaryDirectory(prefix="nid-export-") as tmp:
            out = Path(tmp) / "ns"
            cfg = resolve_config(
                overrides=[f"export.frames={args.frames}", f"export.images={images}"]
            )
            t0 = time.perf_counter()
            summary = export_run(args.run, out, cfg, progress=False)
            seconds = time.perf_counter() - t0
            leaked = []
            for image in sorted((out / "images").glob("*.png")):
                rgb = cv2.imread(str(image))[..., ::-1]
                keep = cv2.imread(str(out / "masks" / image.name), cv2.IMREAD_UNCHANGED) > 0
                person = yolo(np.ascontiguousarray(rgb)).mask
                leaked.append(float((person & keep).mean()))
        print(
            f"{images:10s}  {summary.exported:6d}  {seconds:8.2f}  "
            f"{100 * summary.ignored_share[0]:9.1f}  {100 * np.mean(leaked):13.2f}  "
            f"{100 * np.max(leaked):5.2f}",
            flush=True,
        )
        bars.check(f"{images} export seconds", seconds, 10.0)
        bars.check(f"{images} leaked person pixels, worst image %", 100 * max(leaked), 0.5)
    bars.finish(args.check)


if __name__ == "__main__":
    main()
