"""``nid slam FRAMES -o OUT_DIR [--resume CKPT]``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.config import resolve_config

from .common import common_options, out_option, report, threads_option, with_logging


@click.command()
@click.argument("frames", type=click.Path(path_type=Path))
@out_option("out_dir", "Output folder for traj.txt, ckpt.pt and log.jsonl.")
@click.option(
    "--resume",
    type=click.Path(path_type=Path),
    help="Continue from this checkpoint (same sequence and config).",
)
@click.option(
    "--overwrite",
    is_flag=True,
    help="Replace an earlier run in OUT (its traj.txt, log.jsonl, ckpt.pt, masks.h5 and "
    "inpainted.h5); without it such a folder is refused, so that a rerun that fails never "
    "leaves the old run and the new one mixed.",
)
@click.option(
    "--deterministic",
    is_flag=True,
    help="Fixed order, seeds, thread count and torch algorithms: a resumed run "
    "reproduces an uninterrupted one.",
)
@click.option(
    "--end",
    type=click.IntRange(min=1),
    metavar="N",
    help="One past the last frame to process, as in preprocess (then checkpoint); "
    "--resume goes on from the checkpoint to it.",
)
@click.option(
    "--save-inpainted",
    is_flag=True,
    help="Also write OUT/inpainted.h5, the frames with their dynamic regions repaired.",
)
@click.option(
    "--save-masks",
    is_flag=True,
    help="Also write OUT/masks.h5, the dynamic masks used (segmenter and motion parts).",
)
@click.option(
    "--record",
    type=click.Path(path_type=Path),
    metavar="FILE.rrd",
    help="Also write a rerun recording of the run (poses, images, masks, map); "
    "`rerun FILE.rrd` opens it. Needs pip install 'nidtools[viz]'.",
)
@threads_option("slam.threads")
@common_options("slam.motion.enabled=false")
@with_logging
def slam(
    frames: Path,
    out_dir: Path,
    resume,
    overwrite: bool,
    deterministic: bool,
    end,
    save_inpainted: bool,
    save_masks: bool,
    record,
    threads,
    configs,
    overrides,
    quiet,
) -> None:
    """Track the camera and map the static scene of FRAMES (a frames.h5 from preprocess).

    Without --config, the presets preprocess used for FRAMES apply (bonn picks the
    hybrid front-end).

    Writes OUT/traj.txt (TUM format, camera-to-world in the ground truth's frame,
    one line per frame as it is tracked), OUT/ckpt.pt (every slam.checkpoint_every
    frames and at the end) and OUT/log.jsonl (per-frame timings and losses).
    """
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.slam import run_slam

    if record is not None:
        from nidtools.artifacts.base import check_writable
        from nidtools.viz import require_rerun

        require_rerun()  # before any work: one line that says what to install
        check_writable(record)

    base = None
    if resume is not None and not configs:
        # Resume with the config the checkpoint was made with, unless --config says otherwise.
        from nidtools.config import config_from_yaml
        from nidtools.slam.checkpoint import load_checkpoint

        base = config_from_yaml(load_checkpoint(resume)["config_yaml"])
    elif not configs:
        from nidtools.slam.pipeline import frames_presets

        configs = frames_presets(frames)
    config = resolve_config(configs, {"slam.threads": threads}, overrides, base=base)
    summary = run_slam(
        frames,
        out_dir,
        config,
        resume=resume,
        overwrite=overwrite,
        deterministic=deterministic,
        progress=not quiet,
        end=end,
        save_inpainted=save_inpainted,
        save_masks=save_masks,
        record=record,
    )
    report(summary.lines(), quiet)
