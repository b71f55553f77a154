"""Benchmark the dynamic-scene parts of ``nid slam`` on synthetic sequences with exact ground truth.

    python bench/bench_dynamic.py [--frames 100] [--set KEY=VALUE ...]

Two sequences of the same room and camera path from ``nid synth`` (seed 0):
``synth-static`` and ``synth-walking`` (two people close to the camera, 20-40% of
many frames). Runs: static; walking with the generator's masks; walking with masking
off (the static baseline). Prints ATE RMSE, seconds per frame (and the overhead of
the dynamic parts over the static run), inpainting against the actor-free ground
truth (share of masked pixels filled, median depth error, colour PSNR), and the mesh
metrics against the part of the room the camera saw, with the share of mesh
vertices within 10 cm of an actor's body.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def nid(*args) -> str:
    res = subprocess.run(
        [sys.executable, "-m", "cli.main", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        sys.exit(f"nid {' '.join(map(str, args))} failed:\n{res.stderr}")
    return res.stdout


def seconds_per_frame(run: Path) -> float:
    recs = [
        json.loads(ln) for ln in (run / "log.jsonl").read_text().splitlines() if '"frame"' in ln
    ]
    return sum(
        (r.get("t_track_s") or 0) + (r.get("t_map_s") or 0) + (r.get("t_inpaint_s") or 0)
        for r in recs
    ) / len(recs)


def inpaint_metrics(path: Path, seq: Path) -> tuple[float, float, float]:
    from nidtools.artifacts import FramesReader

    fills, errors, sq = [], [], []
    with FramesReader(path) as r:
        for f in r:
            if not f.mask_raw.any():
                continue
            filled = f.mask_raw & ~f.mask
            fills.append(filled.sum() / f.mask_raw.sum())
            gt_d = cv2.imread(str(seq / "static" / "depth" / f"{f.name}.png"), -1) / 5000.0
            gt_c = cv2.imread(str(seq / "static" / "rgb" / f"{f.name}.png"))[:, :, ::-1]
            ok = filled & (gt_d > 0)
            errors.append(np.abs(f.depth_m[ok] - gt_d[ok]))
            sq.append(((f.color_rgb[ok].astype(float) - gt_c[ok].astype(float)) ** 2).mean(1))
    psnr = 10 * np.log10(255**2 / np.concatenate(sq).mean())
    return float(np.mean(fills)), 100 * float(np.median(np.concatenate(errors))), float(psnr)


def actor_vertex_share(mesh: Path, seq: Path) -> float:
    v = np.asarray(trimesh.load(mesh, process=False).vertices)
    rows = [
        ln.split() for ln in (seq / "actors.txt").read_text().splitlines() if not ln.startswith("#")
    ]
    near = np.zeros(len(v), bool)
    for x, y, z, h, r in np.unique(np.array([[float(c) for c in row[2:]] for row in rows]), axis=0):
        near |= (
            (v[:, 2] > 0.12) & (v[:, 2] < z + h) & (np.hypot(v[:, 0] - x, v[:, 1] - y) < r + 0.1)
        )
    return float(near.mean())


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    sets = [x for o in args.overrides for x in ("--set", o)]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in ("static", "walking"):
            nid("synth", tmp / name, "--config", f"synth-{name}", "--frames", args.frames, "-q")
        nid("preprocess", tmp / "static", "-o", tmp / "pre_static", "--segmenter", "none", "-q")
        nid("preprocess", tmp / "walking", "-o", tmp / "pre_walking", "--masks-dir", "masks", "-q")
        plan = [
            ("static", tmp / "pre_static", tmp / "static", []),
            ("walking, masked", tmp / "pre_walking", tmp / "walking", ["--save-inpainted"]),
            (
                "walking, no masking",
                tmp / "pre_walking",
                tmp / "walking",
                ["--set", "slam.use_masks=false"],
            ),
        ]
        for name, pre, seq, extra in plan:
            run = tmp / name.replace(", ", "_").replace(" ", "_")
            nid("slam", pre / "frames.h5", "-o", run, "-q", *extra, *sets)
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
                "actor_share": actor_vertex_share(run / "mesh.ply", tmp / "walking"),
                "inpaint": inpaint_metrics(run / "inpainted.h5", seq)
                if "--save-inpainted" in extra
                else None,
            }
    base = rows["static"]["s_per_frame"]
    print(
        f"{'run':<22} {'ATE cm':>7} {'s/frame':>8} {'vs static':>9}  "
        "mesh acc / comp / ratio   actor vertices"
    )
    for name, r in rows.items():
        rec = r["recon"]
        print(
            f"{name:<22} {r['ate_cm']:>7.2f} {r['s_per_frame']:>8.2f} "
            f"{100 * (r['s_per_frame'] / base - 1):>+8.0f}%  "
            f"{rec['accuracy_cm']:.2f} / {rec['completion_cm']:.2f} cm / "
            f"{rec['completion_ratio_pct']:.1f}%"
            f"   {100 * r['actor_share']:.3f}%"
        )
    fill, derr, psnr = rows["walking, masked"]["inpaint"]
    print(
        f"inpainting: {100 * fill:.1f}% of masked pixels filled, median depth error {derr:.2f} cm, "
        f"colour PSNR {psnr:.1f} dB (filled pixels vs the actor-free render)"
    )
    ratio = rows["walking, masked"]["ate_cm"] / rows["static"]["ate_cm"]
    print(f"masked ATE / static ATE: {ratio:.2f}")


if __name__ == "__main__":
    main()
