"""``nid synth OUT_DIR``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.config import resolve_config

from .common import common_options, config_option, report, with_logging


@click.command()
@click.argument("out_dir", type=click.Path(path_type=Path))
@config_option("--frames", key="synth.frames", type=int, metavar="N", help="Number of frames.")
@config_option("--width", key="synth.width", type=int, help="Image width.")
@config_option("--height", key="synth.height", type=int, help="Image height.")
@config_option("--actors", key="synth.actors", type=int, help="Walking people; 0 for none.")
@config_option(
    "--actor-speed",
    key="synth.actor_speed_mps",
    type=float,
    help="Walking speed, m/s (~0.1: 'sitting').",
)
@config_option(
    "--objects",
    key="synth.objects",
    type=int,
    help="Boxes pushed across the floor: movers that are not people.",
)
@config_option(
    "--camera-speed", key="synth.camera_speed", type=float, help="Scale of the camera path's speed."
)
@config_option(
    "--motion",
    key="synth.camera_motion",
    help="Camera motion: hand-held sway, fast turns in place (like fr1/rpy), or one "
    "closed loop over the sequence.",
)
@config_option(
    "--seed", key="synth.seed", type=int, help="Random seed; the same seed gives the same sequence."
)
@config_option(
    "--noise/--no-noise", key="synth.noise", default=None, help="Kinect-like sensor noise."
)
@config_option(
    "--exposure",
    key="synth.exposure",
    type=float,
    metavar="A",
    help="Auto-exposure: colour gains wandering within exp(+-A) (0.25: a real sensor's).",
)
@common_options("synth.actor_speed_mps=0.5")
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
    exposure,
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
        "synth.exposure": exposure,
        "synth.camera_motion": motion,
        "synth.seed": seed,
        "synth.noise": noise,
    }
    config = resolve_config(configs, flags, overrides)
    summary = run_synth(out_dir, config, progress=not quiet)
    report(summary.lines(), quiet)
