"""Benchmark ``nid slam``: accuracy and speed on TUM fr1/rpy and on a synthetic static room.

    python bench/bench_slam.py                 # both
    python bench/bench_slam.py --only fr1      # the 200 fr1/rpy frames of ../shared/data
    python bench/bench_slam.py --only synth    # 100 frames from `nid synth --config synth-static`
    python bench/bench_slam.py --set slam.mapping.iters=8   # any config override
    python bench/bench_slam.py --baseline a5e8d4e    # and the old code, in this run
    python bench/bench_slam.py --pace both     # offline and --pace realtime, one after the other

Each sequence is preprocessed (the shared YOLO model when present, else no
segmentation), then slam runs in a fresh process with the default config and the
figures are printed: seconds per frame (tracking and mapping apart), peak memory
(of this process and of the mapping process beside it, from log.jsonl's ``run`` record),
ATE RMSE with `nid evaluate` defaults, and for the synthetic room the mesh metrics
against the generator's mesh of what the camera saw (mesh_seen.ply). With
``--baseline REV`` slam (and extract-mesh) also run on the old code, on the same
frames, one after the other with this checkout's, and a ratio row follows each pair.
With ``--pace both`` each sequence runs offline and then at the sensor's rate
(``--pace realtime``: frames this machine cannot track in time are dropped), and the rows
say how many frames and mapping rounds were dropped; ATE is over the frames tracked.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import FR1_RPY_200, REPO, SHARED_MODEL, add_baseline_option, checkout, nid
from nidtools.artifacts.slam_log import LOG_FILENAME, frame_records, last_run, read_records

FR1 = FR1_RPY_200
MODEL = SHARED_MODEL


def slam_figures(
    frames: Path, out: Path, gt: Path, overrides: list[str], code: Path | None = None
) -> dict:
    """``nid slam`` (of the checkout ``code``; None: this one) on ``frames``; scored by
    this checkout's ``nid evaluate``."""
    sets = [x for o in overrides for x in ("--set", o)]
    nid("slam", frames, "-o", out, "--overwrite", *sets, code=code)
    lines = read_records(out / LOG_FILENAME)
    records = frame_records(lines)
    run = last_run(lines)  # the call's closing record: peak memory of both processes
    assert run is not None, f"nid slam wrote no closing run record in {out}"
    n = len(records)
    track = sum(r.get("t_track_s") or 0 for r in records) / n
    mapping = sum(r.get("t_map_s") or 0 for r in records) / n
    metrics = out / "traj_metrics.json"
    nid("evaluate", out / "traj.txt", "--gt", gt, "-o", metrics, "-q", code=REPO)
    ate = json.loads(metrics.read_text())["trajectories"][0]["ate"]["trans_m"]["rmse"]
    return {
        "frames": n,
        "dropped": run.get("dropped", 0),
        "rounds_dropped": run.get("rounds_dropped", 0),
        "track_s": track,
        "map_s": mapping,
        "ate_cm": 100 * ate,
        "peak_mb": run["peak_rss_mb"],
        "map_peak_mb": run["mapping_peak_rss_mb"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--only", choices=["fr1", "synth"])
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument(
        "--pace",
        choices=["offline", "realtime", "both"],
        default="offline",
        help="slam.pace of the runs; both: offline then realtime, one after the other",
    )
    add_baseline_option(ap)
    args = ap.parse_args()
    if args.baseline and args.pace == "both":
        sys.exit("--pace both compares two paces of this checkout; leave out --baseline")
    old = checkout(args.baseline) if args.baseline else None
    versions = [(f"old: {args.baseline}", old), ("this checkout", None)] if old else [("", None)]
    if args.pace == "both":
        versions = [("offline", None), ("realtime", None)]
    elif args.pace == "realtime":
        args.overrides.append("slam.pace=realtime")

    def sets(label: str) -> list[str]:
        pace = [f"slam.pace={label}"] if label in ("offline", "realtime") else []
        return [*args.overrides, *pace]

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only in (None, "fr1"):
            if not FR1.exists():
                sys.exit(f"missing {FR1} (see ../shared/data/README.md)")
            seg = ["--model", MODEL] if MODEL.exists() else ["--segmenter", "none"]
            nid("preprocess", FR1, "-o", tmp / "fr1", "-q", *seg)
            for label, code in versions:
                fig = slam_figures(
                    tmp / "fr1" / "frames.h5",
                    tmp / f"fr1-{code is None}-{label}",
                    FR1 / "groundtruth.txt",
                    sets(label),
                    code,
                )
                rows.append(("TUM fr1/rpy (200 frames, 640x480)", label, fig, None))
        if args.only in (None, "synth"):
            seq = tmp / "synth"
            nid("synth", seq, "--config", "synth-static", "-q")
            nid("preprocess", seq, "-o", tmp / "synth_run", "--segmenter", "none", "-q")
            for label, code in versions:
                run = tmp / f"synth_run-{code is None}-{label}"
                fig = slam_figures(
                    tmp / "synth_run" / "frames.h5", run, seq / "groundtruth.txt",
                    sets(label), code,
                )  # fmt: skip
                nid("extract-mesh", run / "ckpt.pt", "-o", run / "mesh.ply", "-q", code=code)
                recon = run / "recon.json"
                nid(
                    "evaluate", "--mesh", run / "mesh.ply", "--gt-mesh", seq / "mesh_seen.ply",
                    "-o", recon, "-q", code=REPO,
                )  # fmt: skip
                rows.append(
                    (
                        "nid synth static room (100 frames, 640x480)",
                        label,
                        fig,
                        json.loads(recon.read_text())["reconstruction"],
                    )
                )
    print(
        f"{'sequence':<46} {'s/frame':>8} {'track':>7} {'map':>7} {'peak MB':>8} "
        f"{'+ mapper':>8} {'ATE cm':>7}  mesh"
    )
    for k, (name, label, fig, recon) in enumerate(rows):
        total = fig["track_s"] + fig["map_s"]
        mesh = ""
        if recon:
            mesh = (
                f"acc {recon['accuracy_cm']:.2f} cm, comp {recon['completion_cm']:.2f} cm, "
                f"ratio {recon['completion_ratio_pct']:.1f}%"
            )
        print(
            f"{name:<46} {total:>8.2f} {fig['track_s']:>7.2f} {fig['map_s']:>7.2f} "
            f"{fig['peak_mb']:>8.0f} {fig['map_peak_mb']:>8.0f} {fig['ate_cm']:>7.2f}  {mesh}"
            + (f"  ({label})" if label else "")
            + (
                f"  dropped {fig['dropped']} frames, {fig['rounds_dropped']} rounds"
                if fig["dropped"] or fig["rounds_dropped"]
                else ""
            )
        )
        if old is not None and k % 2 == 1:  # the pair old, new of one sequence
            before = rows[k - 1][2]
            t_old = before["track_s"] + before["map_s"]
            track = fig["track_s"] / before["track_s"]
            ate = fig["ate_cm"] / before["ate_cm"]
            print(
                f"{'':<46} s/frame new / old {total / t_old:.2f}x, track {track:.2f}x, "
                f"ATE {ate:.2f}x (one after the other)"
            )


if __name__ == "__main__":
    main()
