"""``nid slam`` against Open3D's dense RGB-D SLAM, side by side, on real and synthetic data.

    python bench/bench_baselines.py                        # every sequence
    python bench/bench_baselines.py --only real            # the TUM and Bonn segments of ../shared
    python bench/bench_baselines.py --only crowd           # people pasted into fr1/rpy
    python bench/bench_baselines.py --only rpy_first200 --only synth-loop
    python bench/bench_baselines.py --set slam.graph.enabled=false   # nid with overrides
    python bench/bench_baselines.py --cache /tmp/nidbench  # keep the sequences for reruns

Sequences:

* every TUM folder in ``../shared/data/tum`` and every Bonn RGB-D Dynamic folder in
  ``../shared/data/bonn`` with depth, ground truth and at least ``--min-frames`` frames
  (fr1/rpy first 200, fr1/rpy from 600, fr1/xyz first 10, the Bonn ``crowd`` segment
  206-430; shorter ones, and a missing folder, are listed as skipped);
* crowds on real frames where no real crowd is at hand: ``bench/crowd.py`` pastes three
  walking people (cut from fr3/walking_xyz) into fr1/rpy first 200 and from 600, on
  30-76% of the view (``fr1_rpy_crowd``, ``fr1_rpy600_crowd``; YOLO finds them);
* ``nid synth`` rooms with different motion (static scenes, exact ground truth):
  slow hand-held (300 frames, half the default camera speed), fast rotation in place
  like fr1/rpy (``synth-rotation``, 200 frames) and one closed loop through the room
  (``synth-loop``, 600 frames, returns to its start);
* memory: nid's peak memory (tracking and mapping processes together) on the first
  250, 500 and all 1000 frames of a 1000-frame loop (``--memory-frames``).

nid runs as a user runs it: ``nid preprocess`` (the shared YOLO model on real frames
when present, no segmentation on the synthetic ones), then ``nid slam`` with the
default config (and ``--set`` overrides) in a fresh process. Open3D
(``bench/open3d_slam.py``) runs as its own example runs it, on the raw files. Both
trajectories are scored by ``nid evaluate`` (ATE RMSE after SE(3) alignment, equal to
evo's to 1e-13, see tests/evaluate). s/frame is the SLAM loop's wall time per frame:
``nid slam``'s own total (the mapping process's start included, Python's imports
not) and Open3D's loop (image reading included). Sequences run one after another,
never two timed jobs at once; check ``uptime`` first, since the machine may be shared.
A sequence of fewer than 50 frames (fr1/xyz's 9) is run three times by each, alternating,
and each side's run of median s/frame is kept (``SHORT_FRAMES``).

Open3D is a bench-only extra: ``pip install '.[bench]'`` (its wheel needs Debian's
``libusb-1.0-0``). Without it the bench runs nid alone and says so.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import BONN, REPO, TUM, Bars, add_check_option, nid
from bench._common import SHARED_MODEL as MODEL
from nidtools.artifacts.slam_log import LOG_FILENAME, frame_records, last_run, read_records


@dataclass(frozen=True)
class Sequence:
    name: str
    kind: str  # "real", "crowd" (people pasted into a real sequence) or "synth"
    synth_args: tuple[str, ...] = ()
    path: Path | None = None  # real: the TUM folder; crowd: the static folder it pastes into


SYNTH = [
    Sequence(
        "synth-handheld",
        "synth",
        ("--config", "synth-static", "--frames", "300", "--camera-speed", "0.5"),
    ),
    Sequence("synth-rotation", "synth", ("--config", "synth-rotation")),
    Sequence("synth-loop", "synth", ("--config", "synth-loop")),
]


def real_sequences(min_frames: int) -> tuple[list[Sequence], list[str]]:
    """TUM and Bonn folders with depth and ground truth, and the crowds pasted into the
    fr1/rpy segments; and why others were left out."""
    found, skipped = [], []
    for root in (TUM, BONN):
        if not root.is_dir():
            skipped.append(f"{root} is missing (see ../shared/data/README.md)")
            continue
        more, why = _folders(root, min_frames)
        found += more
        skipped += why
    for src, name, seed in (
        ("rgbd_dataset_freiburg1_rpy_first200", "fr1_rpy_crowd", 0),
        ("rgbd_dataset_freiburg1_rpy_from600", "fr1_rpy600_crowd", 1),
    ):
        if (TUM / src).is_dir():
            found.append(Sequence(name, "crowd", (f"--seed={seed}",), TUM / src))
    return found, skipped


def _folders(root: Path, min_frames: int) -> tuple[list[Sequence], list[str]]:
    found, skipped = [], []
    for d in sorted(root.iterdir()):
        if not (d / "rgb.txt").is_file():
            continue
        if not (d / "depth.txt").is_file() or not (d / "groundtruth.txt").is_file():
            skipped.append(f"{d.name}: no depth or no ground truth")
            continue
        n_depth = sum(1 for ln in (d / "depth.txt").read_text().splitlines() if ln[:1].isdigit())
        if n_depth < min_frames:
            skipped.append(f"{d.name}: {n_depth} depth frames (< {min_frames})")
            continue
        short = (
            d.name.replace("rgbd_dataset_freiburg1_", "fr1_")
            .replace("rgbd_dataset_freiburg3_", "fr3_")
            .replace("rgbd_bonn_", "bonn_")
        )
        found.append(Sequence(short, "real", path=d))
    return found, skipped


def have_open3d() -> str | None:
    """None if Open3D imports, else the one line that says what to install."""
    res = subprocess.run(
        [sys.executable, "-c", "import open3d"], capture_output=True, text=True, cwd=REPO
    )
    if res.returncode == 0:
        return None
    hint = " (and Debian's libusb-1.0-0)" if "libusb" in res.stderr else ""
    return f"Open3D is not installed: pip install '.[bench]'{hint}; running nid alone"


def ate_cm(traj: Path, gt: Path, out: Path) -> float:
    nid("evaluate", traj, "--gt", gt, "-o", out, "-q")
    return 100 * json.loads(out.read_text())["trajectories"][0]["ate"]["trans_m"]["rmse"]


def prepare(seq: Sequence, work: Path) -> tuple[Path, Path, Path]:
    """(dataset folder, frames.h5, ground truth) of a sequence, made once per cache."""
    data = seq.path if seq.kind == "real" else work / "data"
    if seq.kind == "crowd":  # the folder name keeps the camera (freiburg1) detectable
        data = work / "rgbd_dataset_freiburg1_crowd"
    frames = work / "pre" / "frames.h5"
    if seq.kind == "synth" and not (data / "rgb.txt").is_file():
        nid("synth", data, *seq.synth_args, "-q")
    if seq.kind == "crowd" and not (data / "rgb.txt").is_file():
        crowd = [sys.executable, str(REPO / "bench" / "crowd.py"), str(seq.path), str(data)]
        subprocess.run([*crowd, *seq.synth_args], check=True, cwd=REPO, capture_output=True)
    if not frames.is_file():
        if seq.kind in ("real", "crowd"):
            seg = ["--model", MODEL] if MODEL.exists() else ["--segmenter", "none"]
        else:
            seg = ["--segmenter", "none"]
        nid("preprocess", data, "-o", work / "pre", "-q", *seg)
    return data, frames, data / "groundtruth.txt"


def motion_outside_share(masks_h5: Path, dilate_px: int = 7) -> float:
    """Mean share of a frame that only the motion masks flagged, farther than
    ``dilate_px`` from the segmenter's mask (the crowds issue's bar: under 2%)."""
    import cv2
    import numpy as np

    from nidtools.artifacts.masks import MOTION, SEGMENTER, read_masks

    _, masks = read_masks(masks_h5)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1,) * 2)
    shares = [
        np.mean((m == MOTION) & (cv2.dilate((m == SEGMENTER).astype(np.uint8), k) == 0))
        for m in masks
    ]
    return float(np.mean(shares)) if shares else 0.0


def run_nid(frames: Path, gt: Path, out: Path, sets: list[str]) -> dict:
    t0 = time.perf_counter()
    nid("slam", frames, "-o", out, "--overwrite", "--save-masks", *sets)
    command_s = time.perf_counter() - t0
    records = read_records(out / LOG_FILENAME)
    run = last_run(records)  # the call's closing record
    assert run is not None, f"nid slam wrote no closing run record in {out}"
    recs = frame_records(records)
    tracked, seconds = run["tracked"], run["seconds"]
    total = tracked + run["skipped"]
    parts = {
        k: sum(r.get(f"t_{k}_s") or 0 for r in recs) / max(len(recs), 1)
        for k in ("track", "graph", "map")
    }
    return {
        "frames": total,
        "tracked": tracked,
        "seconds": seconds,
        "s_per_frame": seconds / total,
        "command_s": command_s,
        "first_map_s": recs[0].get("t_map_s") or 0.0,
        "first_frame_s": run["first_frame_s"],
        "peak_mb": run["peak_rss_mb"] + run["mapping_peak_rss_mb"],
        "keyframes": run["keyframes"],
        "lost": run.get("lost", 0),
        "recovered": run.get("recovered", 0),
        "motion_outside_pct": 100 * motion_outside_share(out / "masks.h5"),
        "ate_cm": ate_cm(out / "traj.txt", gt, out / "metrics.json"),
        **{f"{k}_s": v for k, v in parts.items()},
    }


def run_open3d(data: Path, gt: Path, out: Path, reuse: bool) -> dict:
    cached = out / "open3d.json"
    if reuse and cached.is_file():
        fig = json.loads(cached.read_text())
        # Its time is of another moment of a shared machine: say so wherever it is shown.
        fig["cached_utc"] = _utc(cached.stat().st_mtime)
        return fig
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = subprocess.run(
        [
            sys.executable,
            str(REPO / "bench" / "open3d_slam.py"),
            str(data),
            str(out / "traj.txt"),
            "--json",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    if res.returncode != 0:
        sys.exit(f"Open3D failed on {data}:\n{res.stderr}")
    command_s = time.perf_counter() - t0
    fig = json.loads(res.stdout.strip().splitlines()[-1])
    fig["s_per_frame"] = fig["seconds"] / fig["frames"]
    fig["command_s"] = command_s
    fig["ate_cm"] = ate_cm(out / "traj.txt", gt, out / "metrics.json")
    cached.write_text(json.dumps(fig))
    return fig


SHORT_FRAMES = 50
SHORT_REPEATS = 3
"""A sequence of fewer frames than ``SHORT_FRAMES`` is run ``SHORT_REPEATS`` times by each
tool, alternating, and each tool's run of median seconds per frame is kept: on fr1/xyz's
9 frames the first frame's map and the process start weigh as much as the rest, and one
run each gave ratios of 0.74-1.09 with the same code (2026-12-22, alternating x2)."""


def _median_run(figs: list[dict | None]) -> dict | None:
    """The run of median seconds per frame (the lower middle of an even count), with each
    run's seconds per frame; None for a tool that did not run."""
    runs = [f for f in figs if f is not None]
    if not runs:
        return None
    pick = dict(sorted(runs, key=lambda f: f["s_per_frame"])[(len(runs) - 1) // 2])
    pick["runs_s_per_frame"] = [f["s_per_frame"] for f in runs]
    return pick


def _picks(only: str, seq: Sequence) -> bool:
    """Whether ``--only`` names the sequence: its kind, or part of its name."""
    return only == seq.kind or only in seq.name


def _utc(seconds: float) -> str:
    import datetime as dt

    return dt.datetime.fromtimestamp(seconds, dt.UTC).strftime("%Y-%m-%d %H:%M UTC")


def path_length_m(gt: Path, frames: Path) -> float:
    """Length of the ground-truth path over the frames' time span."""
    import numpy as np

    from nidtools.artifacts.frames import FramesReader
    from nidtools.trajectory import read_tum_trajectory

    with FramesReader(frames) as r:
        t0, t1 = float(r.timestamps_s[0]), float(r.timestamps_s[-1])
    traj = read_tum_trajectory(gt)
    keep = (traj.timestamps_s >= t0) & (traj.timestamps_s <= t1)
    p = traj.T_world_cam[keep, :3, 3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--only",
        action="append",
        default=[],
        help="real, crowd, synth, or (part of) a sequence's name",
    )
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--cache", type=Path, help="keep the sequences here for reruns")
    ap.add_argument(
        "--reuse-open3d",
        action="store_true",
        help="take Open3D's figures from an earlier run in --cache (its times then come from"
        " another moment of a shared machine: compare ATE only)",
    )
    ap.add_argument("--min-frames", type=int, default=10)
    add_check_option(ap)
    ap.add_argument(
        "--json",
        type=Path,
        help="write the figures here (default: bench/results/baselines-<UTC time>.json, with"
        " the machine, its load and the commit; docs/benchmarks.md's tables come from them)",
    )
    ap.add_argument("--no-json", action="store_true", help="write no result file")
    ap.add_argument(
        "--memory-frames",
        type=int,
        default=1000,
        help="frames of the memory run (a loop through the room at 640x480); 0 skips it",
    )
    args = ap.parse_args()
    sets = [x for o in args.overrides for x in ("--set", o)]
    real, skipped = real_sequences(args.min_frames)
    seqs = [s for s in real + SYNTH if not args.only or any(_picks(o, s) for o in args.only)]
    missing = have_open3d()
    if missing:
        print(missing)
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores; run nothing else meanwhile)")
    for why in skipped:
        print(f"skipped {why}")
    rows = []
    started = time.time()
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as scratch:
        root = args.cache or Path(scratch)
        for seq in seqs:
            work = root / seq.name
            data, frames, gt = prepare(seq, work)
            fig = {"name": seq.name, "kind": seq.kind, "path_m": path_length_m(gt, frames)}
            fig["nid"] = run_nid(frames, gt, root / "runs" / seq.name, sets)
            fig["open3d"] = (
                None if missing else run_open3d(data, gt, work / "open3d", args.reuse_open3d)
            )
            if fig["nid"]["frames"] < SHORT_FRAMES:  # noisy: the median of a few, alternating
                nids, o3ds = [fig["nid"]], [fig["open3d"]]
                for _ in range(SHORT_REPEATS - 1):
                    nids.append(run_nid(frames, gt, root / "runs" / seq.name, sets))
                    if not missing and not args.reuse_open3d:
                        o3ds.append(run_open3d(data, gt, work / "open3d", False))
                fig["nid"], fig["open3d"] = _median_run(nids), _median_run(o3ds)
            rows.append(fig)
            print_row(fig, header=len(rows) == 1)
        print_footer(rows)
        check_bars(rows, args.check)
        memory = None
        if args.memory_frames and (not args.only or "memory" in args.only):
            memory = memory_run(root / "memory", args.memory_frames, sets)
    if not args.no_json:
        out = (
            args.json
            or RESULTS / f"baselines-{time.strftime('%Y%m%dT%H%MZ', time.gmtime(started))}.json"
        )
        figures = {"overrides": args.overrides, "only": args.only, "rows": rows, "memory": memory}
        write_result(out, figures, started, load_before)
        print(f"wrote {out}")


RESULTS = Path(__file__).resolve().parent / "results"
"""Where the benches' result files go, one per run (``bench/results_table.py`` reads them)."""


def write_result(path: Path, figures: dict, started: float, load_before: float) -> None:
    """``figures`` with what makes them comparable: the commit (and whether the tree had
    changes), the machine, its load before and after, and when the run was."""
    import platform

    def git(*a: str) -> str:
        res = subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True)
        return res.stdout.strip() if res.returncode == 0 else ""

    record = {
        "bench": "baselines",
        "started_utc": _utc(started),
        "finished_utc": _utc(time.time()),
        "commit": git("rev-parse", "--short=12", "HEAD"),
        "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
        },
        "load_before": load_before,
        "load_after": os.getloadavg()[0],
        **figures,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=1))
    tmp.replace(path)


def memory_run(work: Path, frames: int, sets: list[str]) -> list[dict]:
    """Peak memory of nid slam on the first quarter, half and all of a long sequence."""
    seq = Sequence("memory", "synth", ("--config", "synth-loop", "--frames", str(frames)))
    _, h5, gt = prepare(seq, work)
    out = []
    print(f"memory: nid slam on the first N frames of a {frames}-frame loop at 640x480")
    for n in (frames // 4, frames // 2, frames):
        fig = run_nid(h5, gt, work / f"run{n}", [*sets, "--end", str(n)])
        fig["frames"] = n
        out.append(fig)
        print(
            f"  {n:>5} frames: peak {fig['peak_mb']:.0f} MB (tracking + mapping processes), "
            f"{fig['keyframes']} keyframes, {fig['s_per_frame']:.3f} s/frame, "
            f"ATE {fig['ate_cm']:.2f} cm",
            flush=True,
        )
    a, b = out[0], out[-1]
    per_frame = (b["peak_mb"] - a["peak_mb"]) / max(b["frames"] - a["frames"], 1)
    print(
        f"  {per_frame * 1000:.0f} MB more per 1000 frames past the first {a['frames']}; "
        f"{b['peak_mb'] / a['peak_mb']:.2f}x the memory for {b['frames'] / a['frames']:.0f}x "
        "the frames"
    )
    return out


def print_row(fig: dict, header: bool) -> None:
    if header:
        print(
            f"{'sequence':<22}{'frames':>7}{'path m':>8} | {'nid ATE':>8}{'O3D ATE':>9}"
            f"{'ratio':>7} | {'nid s/f':>8}{'O3D s/f':>8}{'ratio':>7} | {'track':>6}{'graph':>6}"
            f"{'map':>6}{'init s':>7}{'1st s':>6}{'kf':>4}{'lost':>5}{'rec':>4}{'mot%':>6}"
            f"{'peak MB':>8}{'cmd':>6}"
        )
    n, o = fig["nid"], fig["open3d"]
    o_ate = f"{o['ate_cm']:>9.2f}" if o else f"{'-':>9}"
    o_spf = f"{o['s_per_frame']:>8.3f}" if o else f"{'-':>8}"
    r_ate = f"{n['ate_cm'] / o['ate_cm']:>7.2f}" if o else f"{'-':>7}"
    r_spf = f"{n['s_per_frame'] / o['s_per_frame']:>7.2f}" if o else f"{'-':>7}"
    r_cmd = (
        f"{n['command_s'] / o['command_s']:>6.2f}"
        if o and "command_s" in n and o.get("command_s")
        else f"{'-':>6}"
    )
    print(
        f"{fig['name']:<22}{n['frames']:>7}{fig['path_m']:>8.2f} | {n['ate_cm']:>8.2f}{o_ate}"
        f"{r_ate} | {n['s_per_frame']:>8.3f}{o_spf}{r_spf} | {n['track_s']:>6.3f}"
        f"{n['graph_s']:>6.3f}{n['map_s']:>6.3f}{n['first_map_s']:>7.2f}"
        f"{n['first_frame_s']:>6.1f}{n['keyframes']:>4}{n['lost']:>5}{n['recovered']:>4}"
        f"{n['motion_outside_pct']:>6.2f}{n['peak_mb']:>8.0f}{r_cmd}",
        flush=True,
    )


TIME_RATIO = 0.8
"""Issue 25's bar: nid's SLAM loop at most 0.8x Open3D's time per frame, same run."""

MOTION_OUTSIDE_PCT = 2.0
"""The crowds issue's bar, and the real sensor's (issue 43): motion masks flag under 2% of a
frame away from the segmenter's, on every real and pasted-crowd sequence."""

BONN_ATE_CM = 3.0
BONN_ATE_RATIO = 0.5
"""The real sensor's bars (issue 43) on Bonn RGB-D Dynamic: ATE at most 3 cm and at most
half of Open3D's in the same run."""


def check_bars(rows: list[dict], enforce: bool) -> None:
    """The README's claims, checked on this run: nid's ATE at most Open3D's on every
    sequence both ran, its time per frame at most :data:`TIME_RATIO` of Open3D's where
    both ran in this run, and on the crowds the motion masks' share outside the
    segmenter's mask under :data:`MOTION_OUTSIDE_PCT` on the real and pasted crowds, and on
    Bonn the ATE bars :data:`BONN_ATE_CM` and :data:`BONN_ATE_RATIO`. Exits 1 when one is
    missed and ``enforce``."""
    bars = Bars()
    for r in rows:
        if r["open3d"]:
            bars.check(
                f"{r['name']} ATE nid / Open3D", r["nid"]["ate_cm"] / r["open3d"]["ate_cm"], 1.0
            )
            if not r["open3d"].get("cached_utc"):  # times of one run only
                bars.check(
                    f"{r['name']} s/f nid / Open3D",
                    r["nid"]["s_per_frame"] / r["open3d"]["s_per_frame"],
                    TIME_RATIO,
                )
        if r["kind"] in ("crowd", "real"):
            bars.check(
                f"{r['name']} motion-only %", r["nid"]["motion_outside_pct"], MOTION_OUTSIDE_PCT
            )
        if r["name"].startswith("bonn_"):
            bars.check(f"{r['name']} ATE cm", r["nid"]["ate_cm"], BONN_ATE_CM)
            if r["open3d"]:
                bars.check(
                    f"{r['name']} ATE nid / Open3D",
                    r["nid"]["ate_cm"] / r["open3d"]["ate_cm"],
                    BONN_ATE_RATIO,
                )
    bars.finish(enforce)


def print_footer(rows: list[dict]) -> None:
    with_o3d = [r for r in rows if r["open3d"]]
    if not with_o3d:
        return
    worst = max(with_o3d, key=lambda r: r["nid"]["ate_cm"] / r["open3d"]["ate_cm"])
    ratio = worst["nid"]["ate_cm"] / worst["open3d"]["ate_cm"]
    print(f"worst ATE ratio nid/Open3D: {ratio:.2f} ({worst['name']})")
    for r in with_o3d:
        if r["open3d"].get("cached_utc"):
            print(
                f"{r['name']}: Open3D's figures are cached from {r['open3d']['cached_utc']} "
                "(--reuse-open3d): its s/f and the time ratio compare two moments of a "
                "shared machine; compare ATE only"
            )
    for r in with_o3d:
        if r["open3d"].get("tracking_failures"):
            print(
                f"Open3D's tracking failed on {r['open3d']['tracking_failures']} frames of "
                f"{r['name']} (each kept the pose before it)"
            )
    print(
        "ATE in cm (RMSE, SE(3)-aligned); s/f = seconds per frame of the SLAM loop; track/"
        "graph/map = nid's seconds per frame in each part (mapping runs beside tracking);"
        " init = the first frame's map building, 1st s = seconds from the start to the first"
        " frame tracked and mapped; lost / rec = frames nid found lost / recovered;"
        " mot% = share of a frame only the motion masks flagged, over 7 px from the"
        " segmenter's mask; peak MB = nid's tracking + mapping processes; cmd = nid / Open3D"
        " for the whole commands, Python's imports and start-up included"
    )


if __name__ == "__main__":
    main()
