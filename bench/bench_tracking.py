"""Per-frame tracking cost and its parts, on one core (issue 25: <= 33 ms at 640x480).

    python bench/bench_tracking.py                       # fr1/rpy-200, first 100 frames
    python bench/bench_tracking.py run/x/frames.h5 ...   # any frames files (a crowd's)
    python bench/bench_tracking.py --frames 60 --no-check
    python bench/bench_tracking.py --set slam.tracking.frontend=hybrid   # the bonn preset's

Tracking is everything between a frame read and its pose: the masks (the segmenter's, as
the run uses them), the front-end's view of the frame (its pyramid), the alignment to the
reference keyframe, the motion masks and the retrack they cause, the lost check (and any
recovery), and the keyframe decision with its pose-graph step. It runs here in this
process on one thread, with mapping switched off (``slam.mapping.iters=0``: tracking never
reads the map, so the poses are those of a full run), so nothing else shares the core.
Inpainting (which feeds mapping, not the pose) is timed apart. A throwaway run over the
same frames goes first, untimed: it compiles the compiled loops where this checkout has
not yet (once per machine and edit, a few seconds; its time is printed). Three frames
were not enough: on a machine's first run, the loops a crowd first needs later (its
motion masks' paths) compiled inside the timed frames (the crowd from 600 44.3 ms, then
26.9 ms once compiled).

Each part is the time spent in its function (``FrameInputs.of``, the front-end's ``view``
and ``track``, ``motion_mask``, the lost check, the graph step), summed over the frames
after the first; "other" is the rest of the tracking time. Check ``uptime`` first: the
figures are absolute times, not ratios. On a shared machine one slow moment can take a run
past the bar (a run of 41.8 ms beside runs of 26-31), so each sequence is measured
``--repeat`` times (3 by default, the same poses each time); the bar and the parts are
those of the median run, and every run's figure is printed.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import FR1_RPY_200, SHARED_MODEL, Bars, add_check_option, nid

TARGET_MS = 33.0
"""A 30 Hz camera's frame period: the bar for tracking a frame."""


def _timed(fn, part: str, seconds: dict[str, float]):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            seconds[part] += time.perf_counter() - t0

    return wrapper


def measure(frames_path: Path, n_frames: int, overrides: Sequence[str] = ()) -> dict:
    """Tracking parts (ms per frame) of the first ``n_frames`` of a frames file, with
    the config its presets give and ``overrides`` (``section.key=value``)."""
    from nidtools.artifacts.frames import FramesReader
    from nidtools.config import resolve_config
    from nidtools.slam import system as system_module
    from nidtools.slam.run.plan import frames_presets
    from nidtools.slam.tracking import tracker as tracking
    from nidtools.threads import limit_threads

    limit_threads(1)
    cfg = resolve_config(
        frames_presets(frames_path),
        overrides=[*overrides, "slam.mapping.iters=0", "slam.threads=1"],
    )
    with FramesReader(frames_path) as reader:
        frames = [reader[i] for i in range(min(n_frames, len(reader)))]
        cam = reader.camera.undistorted() if reader.camera.is_distorted else reader.camera
    # The compiled loops are compiled on a machine's first run (and after an edit):
    # a throwaway system on the same frames does that here, outside the timing.
    t0 = time.perf_counter()
    warm = system_module.SlamSystem(cam, cfg.slam)
    for f in frames:
        warm.process(f)
    warm.close()
    warm_s = time.perf_counter() - t0
    seconds: dict[str, float] = defaultdict(float)
    system = system_module.SlamSystem(cam, cfg.slam)
    system.process(frames[0])  # the first frame builds the map: not tracking
    of = tracking.FrameInputs.of.__func__  # type: ignore[attr-defined]
    tracking.FrameInputs.of = classmethod(_timed(of, "masks", seconds))  # type: ignore[method-assign]
    frontend = system.frontend
    frontend.view = _timed(frontend.view, "view (pyramid)", seconds)  # type: ignore[method-assign]
    frontend.track = _timed(frontend.track, "alignment", seconds)  # type: ignore[method-assign]
    motion_mask = tracking.motion_mask
    tracking.motion_mask = _timed(motion_mask, "motion masks", seconds)
    tracker = system.tracker
    tracker._lost_reason = _timed(tracker._lost_reason, "lost check", seconds)  # type: ignore[method-assign]
    send_round = system._send_round
    system._send_round = _timed(send_round, "(mapping round sent)", seconds)  # type: ignore[method-assign]
    try:
        t0 = time.perf_counter()
        results = [system.process(f) for f in frames[1:]]
        wall = time.perf_counter() - t0
    finally:
        tracking.FrameInputs.of = classmethod(of)  # type: ignore[method-assign]
        tracking.motion_mask = motion_mask
    n = len(results)
    inpaint = sum(r.seconds.get("inpaint", 0.0) for r in results)
    seconds["keyframe + graph"] = sum(r.seconds.get("graph", 0.0) for r in results)
    track_s = wall - inpaint - seconds.pop("(mapping round sent)", 0.0)
    parts = {k: 1000 * v / n for k, v in seconds.items()}
    parts["other"] = 1000 * track_s / n - sum(parts.values())
    return {
        "frames": n,
        "size": f"{cam.width}x{cam.height}",
        "tracking_ms": 1000 * track_s / n,
        "parts_ms": parts,
        "inpaint_ms": 1000 * inpaint / n,
        "keyframes": len(system.keyframes),
        "lost": sum(bool(r.lost) for r in results),
        "warm_up_s": warm_s,
    }


def _default_frames(tmp: Path, n_frames: int) -> Path:
    """fr1/rpy-200 preprocessed as a user would (the shared model when present)."""
    args = ["preprocess", str(FR1_RPY_200), "-o", str(tmp / "fr1"), "--end", str(n_frames), "-q"]
    if SHARED_MODEL.is_file():
        args += ["--model", str(SHARED_MODEL)]
    else:
        args += ["--segmenter", "none"]
    nid(*args)
    return tmp / "fr1" / "frames.h5"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("frames", nargs="*", type=Path, help="frames.h5 files (default: fr1/rpy)")
    parser.add_argument("--frames-count", "--frames", dest="n", type=int, default=100)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--repeat", type=int, default=3, metavar="N", help="runs per sequence (median kept)"
    )
    add_check_option(parser)
    args = parser.parse_args()
    sets = "".join(f", {o}" for o in args.overrides)
    print(f"load: {os.getloadavg()[0]:.2f} (1 min); one thread, mapping off{sets}", flush=True)
    bars = Bars()
    with tempfile.TemporaryDirectory() as tmp:
        paths = args.frames or [_default_frames(Path(tmp), args.n)]
        for path in paths:
            runs = sorted(
                (measure(path, args.n, args.overrides) for _ in range(max(args.repeat, 1))),
                key=lambda f: f["tracking_ms"],
            )
            fig = runs[(len(runs) - 1) // 2]  # the median run (the lower one of an even count)
            print(
                f"\n{path} ({fig['frames']} frames at {fig['size']}, {fig['keyframes']} "
                f"keyframes, {fig['lost']} lost)"
            )
            if len(runs) > 1:
                each = ", ".join(f"{f['tracking_ms']:.1f}" for f in runs)
                print(f"  runs, fastest first: {each} ms per frame; the median run's parts:")
            for part, ms in sorted(fig["parts_ms"].items(), key=lambda kv: -kv[1]):
                print(f"  {part:<18} {ms:7.1f} ms  {100 * ms / fig['tracking_ms']:5.1f}%")
            print(f"  {'tracking':<18} {fig['tracking_ms']:7.1f} ms per frame")
            print(f"  {'(inpainting)':<18} {fig['inpaint_ms']:7.1f} ms per frame, apart")
            print(f"  {'(warm-up)':<18} {fig['warm_up_s']:7.1f} s, the same frames untimed first")
            name = path.parent.parent.name if path.parent.name == "pre" else path.parent.name
            bars.check(f"tracking ms per frame, {name}", fig["tracking_ms"], TARGET_MS)
    bars.finish(args.check)


if __name__ == "__main__":
    main()
