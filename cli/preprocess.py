"""``nid preprocess DATASET_DIR -o OUT_DIR``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.config import resolve_config
from nidtools.errors import ConfigError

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
@click.argument("dataset_dir", type=InputPath())
@out_option(
    "out_dir",
    "Output folder; frames.h5 is written there.",
    "run/NAME in the current folder, NAME the dataset folder's name",
)
@click.option(
    "--model",
    type=InputPath(),
    help="Model file of the network segmenter (--segmenter, else the configured one "
    "if it takes a model, else yolo: an Ultralytics YOLO-seg ONNX export).",
)
@config_option(
    "--segmenter",
    key="preprocess.segmenter",
    metavar="NAME",
    help="What marks dynamic objects: yolo, masks or none (the registry "
    "nidtools.preprocess.segmenter.BACKENDS). yolo needs a model (--model, $NID_MODEL, the "
    "config, or the per-user folder: `nid info --models`); when none is found and "
    "yolo was not asked for by name, preprocessing goes on without segmentation, with "
    "one warning, and slam's motion masks alone find the movers.",
)
@click.option(
    "--masks-dir",
    type=InputPath(),
    help="Folder of per-frame mask PNGs for --segmenter masks.",
)
@config_option("--start", key="dataset.start", type=int, metavar="N", help="First frame.")
@config_option(
    "--end",
    key="dataset.end",
    type=int,
    metavar="N",
    shown="the last",
    help="One past the last frame.",
)
@config_option(
    "--stride", key="dataset.stride", type=int, metavar="N", help="Take every N-th frame."
)
@threads_option("preprocess.threads")
@common_options("preprocess.refine.radius_px=7")
@with_logging
def preprocess(
    dataset_dir: Path,
    out_dir: Path,
    model,
    segmenter,
    masks_dir,
    start,
    end,
    stride,
    threads,
    configs,
    overrides,
    quiet,
) -> None:
    """Revise depth, segment movable objects and refine their masks into OUT/frames.h5
    (OUT: run/NAME without -o; `nid slam run/NAME/frames.h5` goes on from there).

    DATASET_DIR is a TUM RGB-D / Bonn folder, a Replica scene in the NICE-SLAM
    layout, or a plain folder (rgb/, depth/, intrinsics.yaml). Without --config the
    preset that fits the layout is used.
    """
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.datasets import detect_layout, preset_for
    from nidtools.preprocess import default_out_dir, run_preprocess
    from nidtools.preprocess.choices import Sources
    from nidtools.preprocess.models import choose_model, model_segmenter
    from nidtools.preprocess.segmenter import backend

    if configs:
        config_why = f"{', '.join(map(str, configs))} (--config)"
    else:
        found = detect_layout(dataset_dir)
        preset = preset_for(dataset_dir, found)
        configs = (preset,) if preset else ()
        config_why = (
            f"preset {preset}, the one for a {found} folder (--config to choose)"
            if preset
            else "the defaults (--config to choose)"
        )
    flags = {
        "preprocess.segmenter": segmenter,
        "preprocess.masks.dir": str(masks_dir) if masks_dir else None,
        "dataset.start": start,
        "dataset.end": end,
        "dataset.stride": stride,
        "preprocess.threads": threads,
    }
    if masks_dir and not segmenter:
        flags["preprocess.segmenter"] = "masks"
    config = resolve_config(configs, flags, overrides)
    if model and not segmenter:
        config.preprocess.segmenter = model_segmenter(config)
    elif model and not backend(config.preprocess.segmenter).takes_model:
        raise ConfigError(f"--segmenter {segmenter} takes no model; drop --model")
    # --model, NID_MODEL, the config, the per-user model folder; none: no segmentation.
    given = segmenter is not None and backend(segmenter).takes_model
    model_why = choose_model(config, str(model) if model else None, segmenter_given=given)
    out_dir = out_dir or default_out_dir(dataset_dir)
    summary = run_preprocess(
        dataset_dir,
        out_dir,
        config,
        progress=not quiet,
        announce=lambda lines: report(lines, quiet),
        sources=Sources(config=config_why, model=model_why),
    )
    report(summary.lines(), quiet)
