"""``nid synth OUT_DIR``."""

from __future__ import annotations

from pathlib import Path

import click

from cli.common import common_options, report, with_logging
from nidtools.config import resolve_config


@click.command()
@click.argument("out_dir", type=click.Path(path_type=Path))
@click.option("--frames", type=int, help="Number of frames [100].")
@click.option("--width", type=int, help="Image width [640].")
@click.option("--height", type=int, help="Image height [480].")
@click.option("--actors", type=int, help="Walking people; 0 for a static scene [2].")
@click.option("--actor-speed", type=float, help="Walking speed, m/s [1.0; ~0.1 for 'sitting'].")
@click.option(
    "--objects",
    type=int,
    help="Boxes pushed across the floor: movers that are not people [0; synth-objects: 1].",
)
@click.option("--camera-speed", type=float, help="Scale of the camera path's speed [1.0].")
@click.option(
    "--motion",
    type=click.Choice(["handheld", "rotation", "loop"]),
    help="Camera motion: hand-held sway, fast turns in place (like fr1/rpy), or one "
    "closed loop over the sequence [handheld].",
)
@click.option("--seed", type=int, help="Random seed; the same seed gives the same sequence [0].")
@click.option("--noise/--no-noise", default=None, help="Kinect-like sensor noise [on].")
@common_options
@with_logging
def synth(
    out_dir: Path,
    frames,
    width,
    height,
    actors,
    actor_speed,
    objects,
    camera_speed,
    motion,
    seed,
    noise,
    configs,
    overrides,
    quiet,
) -> None:
    """Render a synthetic dynamic RGB-D sequence with exact ground truth into OUT_DIR.

    The sequence is in the TUM layout (rgb.txt, depth.txt, groundtruth.txt), so every
    reader and tool works on it, plus what real datasets lack: per-frame masks of the
    actors (masks/), the frames without actors (static/), the static scene's mesh
    (mesh.ply, and mesh_seen.ply for the part the camera saw) and the actors' paths.
    """
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.synth import run_synth

    flags = {
        "synth.frames": frames,
        "synth.width": width,
        "synth.height": height,
        "synth.actors": actors,
        "synth.actor_speed_mps": actor_speed,
        "synth.objects": objects,
        "synth.camera_speed": camera_speed,
        "synth.camera_motion": motion,
        "synth.seed": seed,
        "synth.noise": noise,
    }
    config = resolve_config(configs, flags, overrides)
    summary = run_synth(out_dir, config, progress=not quiet)
    report(summary.lines(), quiet)
