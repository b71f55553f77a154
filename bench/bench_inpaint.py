"""Time background inpainting alone on a synthetic walking sequence.

    python bench/bench_inpaint.py [--frames 100] [--every 10]

Synthesises ``synth-walking`` (640x480, seed 0), preprocesses it with the generator's
masks, then inpaints every masked frame from keyframes taken every ``--every`` frames
at their ground-truth poses (so the figure does not depend on tracking). Prints the
mean time per masked frame and the share of masked pixels filled.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import nid
from nidtools.artifacts import FramesReader
from nidtools.slam.inpaint import inpaint
from nidtools.slam.keyframes import Keyframe


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--every", type=int, default=10, help="keyframe interval")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        nid("synth", tmp / "seq", "--config", "synth-walking", "--frames", args.frames, "-q")
        nid("preprocess", tmp / "seq", "-o", tmp / "pre", "--masks-dir", "masks", "-q")
        with FramesReader(tmp / "pre" / "frames.h5") as reader:
            keyframes: list[Keyframe] = []
            seconds, filled, masked = 0.0, 0, 0
            n = 0
            for f in reader:
                if f.mask.any() and keyframes:
                    t0 = time.perf_counter()
                    res = inpaint(
                        f.color_rgb, f.depth_m, f.mask, f.T_world_cam, reader.camera, keyframes
                    )
                    seconds += time.perf_counter() - t0
                    filled += int(res.filled.sum())
                    masked += res.masked
                    n += 1
                if f.index % args.every == 0:
                    static = np.where(f.mask, np.float32(0), f.depth_m).astype(np.float32)
                    keyframes.append(
                        Keyframe(f.index, f.timestamp_s, f.color_rgb, static, f.T_world_cam)
                    )
    print(
        f"inpainting, {n} masked frames ({reader.camera.width}x{reader.camera.height}, "
        f"up to 5 nearest of {len(keyframes)} keyframes): {1000 * seconds / n:.1f} ms per frame, "
        f"{filled} of {masked} masked pixels filled ({100 * filled / masked:.1f}%)"
    )


if __name__ == "__main__":
    main()
