"""``nid demo``: the whole chain on a freshly synthesised sequence, stage by stage.

synth -> preprocess -> slam -> extract-mesh -> evaluate, then a summary: ATE, the
mesh metrics, where each artifact is and how long each stage took.

The stages talk only through their files, exactly as a user's pipeline would:
synth writes a TUM-layout folder, preprocess reads it and writes ``frames.h5``, and
so on. No network ships with the project, so preprocess uses the generator's
ground-truth masks (the ``masks`` segmenter) instead of YOLO.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from nidtools.artifacts.lock import output_lock
from nidtools.config import Config
from nidtools.evaluate import run_evaluate
from nidtools.mesh import extract_mesh
from nidtools.preprocess import run_preprocess
from nidtools.preprocess.segmenter import set_backend_key
from nidtools.slam import run_slam
from nidtools.synth import run_synth


@dataclass
class DemoReport:
    out_dir: Path
    stage_seconds: dict[str, float] = field(default_factory=dict)
    artifacts: dict[str, Path] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"demo in {self.out_dir}:"]
        for stage, seconds in self.stage_seconds.items():
            out.append(f"  {stage:<13} {seconds:6.1f} s  -> {self.artifacts.get(stage, '')}")
        out += [f"  note: {n}" for n in self.notes]
        return out


def run_demo(out_dir: Path, config: Config, progress: bool = True) -> DemoReport:
    """Synthesise a sequence under ``out_dir/sequence`` and run every stage on it.

    ``config.synth`` sets the sequence; ``config.preprocess`` is used with the
    segmenter forced to ``masks`` on the generator's ``masks/``.
    """
    with output_lock(Path(out_dir), "nid demo"):
        return _run_demo(out_dir=out_dir, config=config, progress=progress)


def _run_demo(out_dir: Path, config: Config, progress: bool = True) -> DemoReport:

    out = Path(out_dir)
    report = DemoReport(out)
    seq_dir = out / "sequence"
    t0 = time.perf_counter()
    synth = run_synth(seq_dir, config, progress=progress, threads=config.preprocess.threads)
    report.stage_seconds["synth"] = time.perf_counter() - t0
    report.artifacts["synth"] = seq_dir
    report.notes.append(
        f"{synth.frames} frames, actors on {100 * synth.dynamic_share_mean:.0f}% "
        "of a frame on average"
    )

    config.preprocess.segmenter = "masks"
    set_backend_key(config.preprocess, "masks", "dir", str(seq_dir / "masks"))
    config.dataset.layout = "tum"
    t0 = time.perf_counter()
    pre = run_preprocess(seq_dir, out, config, progress=progress)
    report.stage_seconds["preprocess"] = time.perf_counter() - t0
    report.artifacts["preprocess"] = pre.output
    report.notes.append(
        "preprocess used the generator's ground-truth masks (segmenter 'masks'): no "
        "segmentation network ships with nidtools; pass --model to `nid preprocess` for YOLO"
    )

    t0 = time.perf_counter()
    slam = run_slam(out / "frames.h5", out, config, progress=progress, overwrite=True)
    report.stage_seconds["slam"] = time.perf_counter() - t0
    report.artifacts["slam"] = out / "traj.txt"
    report.notes.append(
        f"slam: {slam.tracked} frames, {slam.seconds / max(slam.tracked, 1):.2f} s per frame"
    )

    t0 = time.perf_counter()
    mesh = extract_mesh(out / "ckpt.pt", out / "mesh.ply", config.mesh)
    report.stage_seconds["extract-mesh"] = time.perf_counter() - t0
    report.artifacts["extract-mesh"] = mesh.output

    t0 = time.perf_counter()
    ev = run_evaluate(
        config,
        [out / "traj.txt"],
        seq_dir / "groundtruth.txt",
        mesh=out / "mesh.ply",
        gt_mesh=seq_dir / "mesh_seen.ply",
    )
    ev.write_json(out / "metrics.json")
    report.stage_seconds["evaluate"] = time.perf_counter() - t0
    report.artifacts["evaluate"] = out / "metrics.json"
    ate = ev.trajectories[0].ate_trans_m.rmse
    rec = ev.reconstruction
    assert rec is not None  # run_evaluate was given a mesh: it evaluates it or raises
    report.notes.append(
        f"ATE RMSE {100 * ate:.2f} cm; mesh accuracy {rec.accuracy_cm:.2f} cm, completion "
        f"{rec.completion_cm:.2f} cm, completion ratio {rec.completion_ratio_pct:.1f}% "
        "(against the part of the scene the camera saw)"
    )
    return report
