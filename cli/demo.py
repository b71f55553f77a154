"""``nid demo [OUT_DIR]``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.config import resolve_config

from .common import common_options, report, threads_option, with_logging

DEFAULT_DIR = "nid-demo"


@click.command()
@click.argument("out_dir", required=False, default=DEFAULT_DIR, type=click.Path(path_type=Path))
@click.option("--frames", type=int, default=30, show_default=True, help="Frames to synthesise.")
@click.option("--width", type=int, default=320, show_default=True, help="Image width.")
@click.option("--height", type=int, default=240, show_default=True, help="Image height.")
@threads_option("preprocess.threads", "slam.threads", "mesh.threads")
@common_options("slam.motion.enabled=false")
@with_logging
def demo(
    out_dir: Path, frames: int, width: int, height: int, threads, configs, overrides, quiet
) -> None:
    """Run the whole chain on a freshly synthesised dynamic sequence (no data needed).

    OUT_DIR defaults to ./nid-demo.

    Writes OUT_DIR/sequence (the synthetic dataset with its ground truth) and the
    artifacts of every stage, then prints where each is and how long it took.
    """
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.camera import kinect_focal_px
    from nidtools.demo import run_demo

    flags = {
        "synth.frames": frames,
        "synth.width": width,
        "synth.height": height,
        "synth.focal_px": kinect_focal_px(width),
        "preprocess.threads": threads,
        "slam.threads": threads,
        "mesh.threads": threads,
    }
    config = resolve_config(configs or ("tum",), flags, overrides)
    result = run_demo(out_dir, config, progress=not quiet)
    report(result.lines(), quiet)
