"""Benchmark the dynamic-scene parts of ``nid slam`` on synthetic sequences with exact ground truth.

    python bench/bench_dynamic.py [--frames 100] [--keep DIR] [--set KEY=VALUE ...]

Two sequences of the same room and camera path from ``nid synth`` (seed 0):
``synth-static`` and ``synth-walking`` (two people close to the camera, 20-40% of
many frames). Runs: static; walking with the generator's masks; walking without
segmentation, found by slam's motion masks only; walking with masking off (the static
baseline). Prints ATE RMSE, seconds per frame (and the overhead of
the dynamic parts over the static run), inpainting against the actor-free ground
truth (share of masked pixels filled, median depth error, colour PSNR), and the mesh
metrics against the part of the room the camera saw, with the share of mesh
vertices within 10 cm of an actor's body.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import nid
from nidtools.artifacts.slam_log import LOG_FILENAME, frame_records, read_records
from nidtools.evaluate.dynamic import actor_vertex_share, inpainting_metrics


def seconds_per_frame(run: Path) -> dict[str, float]:
    """Mean seconds per frame of tracking, mapping, inpainting, and their total."""
    recs = frame_records(read_records(run / LOG_FILENAME))
    parts = {k: sum(r.get(f"t_{k}_s") or 0 for r in recs) / len(recs) for k in PARTS}
    return {**parts, "total": sum(parts.values())}


PARTS = ("track", "map", "inpaint")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--keep", type=Path, help="write the runs here instead of a temporary folder")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    sets = [x for o in args.overrides for x in ("--set", o)]
    rows = {}
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.keep or Path(scratch)
        for name in ("static", "walking"):
            nid("synth", tmp / name, "--config", f"synth-{name}", "--frames", args.frames, "-q")
        nid("preprocess", tmp / "static", "-o", tmp / "pre_static", "--segmenter", "none", "-q")
        nid("preprocess", tmp / "walking", "-o", tmp / "pre_walking", "--masks-dir", "masks", "-q")
        nid("preprocess", tmp / "walking", "-o", tmp / "pre_walk_none", "--segmenter", "none", "-q")
        plan = [
            ("static", tmp / "pre_static", tmp / "static", []),
            ("walking, masked", tmp / "pre_walking", tmp / "walking", ["--save-inpainted"]),
            ("walking, motion only", tmp / "pre_walk_none", tmp / "walking", []),
            (
                "walking, no masking",
                tmp / "pre_walking",
                tmp / "walking",
                ["--set", "slam.use_masks=false"],
            ),
        ]
        for name, pre, seq, extra in plan:
            run = tmp / ("run_" + name.replace(", ", "_").replace(" ", "_"))
            nid("slam", pre / "frames.h5", "-o", run, "--overwrite", "-q", *extra, *sets)
            nid("extract-mesh", run / "ckpt.pt", "-o", run / "mesh.ply", "-q")
            nid(
                "evaluate",
                run / "traj.txt",
                "--gt",
                seq / "groundtruth.txt",
                "--mesh",
                run / "mesh.ply",
                "--gt-mesh",
                seq / "mesh_seen.ply",
                "-o",
                run / "m.json",
                "-q",
            )
            m = json.loads((run / "m.json").read_text())
            rows[name] = {
                "ate_cm": 100 * m["trajectories"][0]["ate"]["trans_m"]["rmse"],
                "s_per_frame": seconds_per_frame(run),
                "recon": m["reconstruction"],
                "actor_share": actor_vertex_share(
                    trimesh.load(run / "mesh.ply", process=False).vertices,
                    tmp / "walking" / "actors.txt",
                ),
                "inpaint": (
                    inpainting_metrics(run / "inpainted.h5", seq)
                    if "--save-inpainted" in extra
                    else None
                ),
            }
    base = rows["static"]["s_per_frame"]["total"]
    print(
        f"{'run':<22} {'ATE cm':>7} {'s/frame':>8} {'vs static':>9} "
        f"{'track':>6} {'map':>6} {'inpaint':>7}  mesh acc / comp / ratio   actor vertices"
    )
    for name, r in rows.items():
        rec, t = r["recon"], r["s_per_frame"]
        print(
            f"{name:<22} {r['ate_cm']:>7.2f} {t['total']:>8.2f} "
            f"{100 * (t['total'] / base - 1):>+8.0f}% "
            f"{t['track']:>6.2f} {t['map']:>6.2f} {t['inpaint']:>7.2f}  "
            f"{rec['accuracy_cm']:.2f} / {rec['completion_cm']:.2f} cm / "
            f"{rec['completion_ratio_pct']:.1f}%"
            f"   {100 * r['actor_share']:.3f}%"
        )
    ip = rows["walking, masked"]["inpaint"]
    print(
        f"inpainting: {100 * ip.filled_share:.1f}% of masked pixels filled, median depth error "
        f"{ip.depth_median_error_cm:.2f} cm, colour PSNR {ip.psnr_db:.1f} dB "
        "(filled pixels vs the actor-free render)"
    )
    ratio = rows["walking, masked"]["ate_cm"] / rows["static"]["ate_cm"]
    print(f"masked ATE / static ATE: {ratio:.2f}")


if __name__ == "__main__":
    main()
