"""``nid slam FRAMES [-o OUT_DIR]`` and ``nid slam --resume CKPT``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.artifacts.slam_log import LOG_FILENAME
from nidtools.config import parse_override, resolve_config
from nidtools.errors import DatasetError

from .common import (
    InputPath,
    common_options,
    config_option,
    out_option,
    report,
    threads_option,
    with_logging,
)


@click.command()
@click.argument("frames", type=InputPath(), required=False)
@out_option(
    "out_dir",
    "Output folder for traj.txt, ckpt.pt, log.jsonl and groundtruth.txt.",
    "the folder of FRAMES; with --resume, the checkpoint's",
)
@click.option(
    "--resume",
    type=InputPath(),
    metavar="CKPT",
    help="Continue the run of this checkpoint, with the frames and config it was made "
    "with: `nid slam --resume run/x/ckpt.pt` alone goes on.",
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
    help="Also use torch's deterministic algorithms (in the mapping process too). Runs "
    "reproduce without it: the same frames, config and --threads give the same "
    "trajectory and map bit for bit, and a resumed run continues exactly; with "
    "the default tracking, which never reads the map, the trajectory does not depend "
    "on --threads at all.",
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
@config_option(
    "--pace",
    key="slam.pace",
    help="offline: every frame, for as long as it takes (reproducible); realtime: frames "
    "as the sensor delivered them (their timestamps), tracking taking the newest one when "
    "free and mapping what it can beside it; log.jsonl says what was dropped.",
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
    pace,
    threads,
    configs,
    overrides,
    quiet,
) -> None:
    """Track the camera and map the static scene of FRAMES (a frames.h5 from preprocess).

    Without --config, the presets preprocess used for FRAMES apply (bonn picks the
    hybrid front-end). Without -o, the outputs go beside FRAMES.

    Writes OUT/traj.txt (TUM format, camera-to-world in the ground truth's frame,
    one line per frame as it is tracked), OUT/ckpt.pt (every slam.checkpoint_every
    frames and at the end), OUT/log.jsonl (per-frame timings and losses) and, when
    the frames carry a ground truth, OUT/groundtruth.txt (so that `nid evaluate
    traj.txt --gt groundtruth.txt` works in OUT).
    """
    from nidtools.artifacts.base import frames_in
    from nidtools.artifacts.lock import check_free

    # A dataset folder or a busy output folder is refused before the heavy imports.
    if resume is not None:
        check_free(Path(out_dir or Path(resume).parent))
    elif frames is not None:
        frames = frames_in(frames)
        check_free(Path(out_dir or frames.parent))
    # First, while this process is light: the mapping process's server imports torch
    # on another core while this process does (not when one thread is asked for: mapping
    # then runs here, and the import would only take the core of a job beside this one).
    from nidtools.slam.mapping.map_process import start_early

    if 1 not in [threads, *(_threads_set(item) for item in overrides)]:
        start_early(threads)
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.slam import run_slam

    if record is not None:
        from nidtools.artifacts.base import check_writable
        from nidtools.viz import require_rerun

        require_rerun()  # before any work: one line that says what to install
        check_writable(record)

    from nidtools.slam.run.observers import FrameObserver
    from nidtools.slam.run.plan import RunComplete, plan_run

    try:
        plan = plan_run(frames, out_dir, resume, configs)
    except RunComplete as done:
        report([str(done)], quiet)
        return
    config = resolve_config(
        plan.presets,
        {"slam.threads": threads, "slam.pace": pace},
        overrides,
        base=plan.base_config,
    )
    observers: list[FrameObserver] = []
    if record is not None:
        from nidtools.viz import RecordingObserver

        observers.append(RecordingObserver(record, config.viz))
    summary = run_slam(
        plan.frames_path,
        plan.out_dir,
        config,
        resume=resume,
        overwrite=overwrite,
        deterministic=deterministic,
        progress=not quiet,
        end=end,
        save_inpainted=save_inpainted,
        save_masks=save_masks,
        observers=observers,
    )
    report(summary.lines(), quiet)
    if summary.tracked == 0 and summary.frames > 0:
        # Not a result: a trajectory of no pose (all-zero depth gave exit 0, with the
        # reason hidden under -q).
        raise DatasetError(
            f"no frame of {plan.frames_path} could be tracked (skipped: "
            f"{summary.skip_counts}); see {plan.out_dir / LOG_FILENAME}"
        )


def _threads_set(override: str) -> int | None:
    """N of a ``--set slam.threads=N``, else None."""
    keys, value = parse_override(override)
    return value if keys == ["slam", "threads"] and isinstance(value, int) else None
