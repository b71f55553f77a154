"""Time background inpainting alone on a synthetic walking sequence.

    python bench/bench_inpaint.py [--frames 100] [--every 10]
    python bench/bench_inpaint.py --baseline a5e8d4e    # and the old code, in this run

Synthesises ``synth-walking`` (640x480, seed 0), preprocesses it with the generator's
masks, then inpaints every masked frame from keyframes taken every ``--every`` frames
at their ground-truth poses (so the figure does not depend on tracking). Prints the
mean time per masked frame and the share of masked pixels filled. With ``--baseline
REV`` the old code inpaints the same frames first, then this checkout's, in fresh
processes one after the other, and the ratio follows.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import add_baseline_option, checkout, child_json, nid


def child(frames_h5: Path, every: int) -> None:
    """Inpaint every masked frame of ``frames_h5`` (this process's nidtools); print JSON."""
    import numpy as np

    from nidtools.artifacts import FramesReader
    from nidtools.slam.graph.keyframes import Keyframe
    from nidtools.slam.mapping.inpaint import inpaint

    with FramesReader(frames_h5) as reader:
        keyframes: list[Keyframe] = []
        seconds, filled, masked, n = 0.0, 0, 0, 0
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
            if f.index % every == 0:
                static = np.where(f.mask, np.float32(0), f.depth_m).astype(np.float32)
                keyframes.append(
                    Keyframe(f.index, f.timestamp_s, f.color_rgb, static, f.T_world_cam)
                )
        size = f"{reader.camera.width}x{reader.camera.height}"
    print(
        json.dumps(
            {"frames": n, "ms_per_frame": 1000 * seconds / max(n, 1), "filled": filled,
             "masked": masked, "keyframes": len(keyframes), "size": size}
        )
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--every", type=int, default=10, help="keyframe interval")
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    add_baseline_option(ap)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.every)
        return
    old = checkout(args.baseline) if args.baseline else None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        nid("synth", tmp / "seq", "--config", "synth-walking", "--frames", args.frames, "-q")
        nid("preprocess", tmp / "seq", "-o", tmp / "pre", "--masks-dir", "masks", "-q")
        cmd = [__file__, "--child", tmp / "pre" / "frames.h5", "--every", str(args.every)]
        before = child_json(cmd, old) if old is not None else None
        res = child_json(cmd)
    for label, r in ((f"old: {args.baseline}", before), ("", res)):
        if r is None:
            continue
        print(
            f"inpainting, {r['frames']} masked frames ({r['size']}, up to 5 nearest of "
            f"{r['keyframes']} keyframes): {r['ms_per_frame']:.1f} ms per frame, "
            f"{r['filled']} of {r['masked']} masked pixels filled "
            f"({100 * r['filled'] / max(r['masked'], 1):.1f}%)" + (f"  ({label})" if label else "")
        )
    if before is not None:
        print(
            f"time new / old {res['ms_per_frame'] / before['ms_per_frame']:.2f}x, filled pixels "
            f"new / old {res['filled'] / max(before['filled'], 1):.3f} (one after the other)"
        )


if __name__ == "__main__":
    main()
