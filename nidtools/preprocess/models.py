"""Where ``nid preprocess`` finds its segmentation model, without ever downloading one.

In order: ``--model FILE``; the ``NID_MODEL`` environment variable; the chosen
segmenter's ``model`` setting (``preprocess.yolo.model``); the per-user model folder
(platformdirs' user data dir, on Linux ``~/.local/share/nidtools/models``, or
``$XDG_DATA_HOME/nidtools/models``), whose only ``.onnx`` file (or, with several, the
first by name) is used. ``nid info --models`` lists that folder and says how to add a
model. With none found, preprocessing goes on without segmentation and says so in one
warning.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from nidtools.artifacts.base import sha256_file
from nidtools.errors import ConfigError

log = logging.getLogger(__name__)

ENV_VAR = "NID_MODEL"


def user_model_dir() -> Path:
    """The per-user folder of segmentation models (it may not exist)."""
    from platformdirs import user_data_dir

    return Path(user_data_dir("nidtools")) / "models"


def user_models() -> list[Path]:
    """The ``.onnx`` files of :func:`user_model_dir`, by name."""
    folder = user_model_dir()
    return sorted(folder.glob("*.onnx")) if folder.is_dir() else []


def find_model(
    flag: str | None, configured: str | None, key: str = "preprocess.yolo.model"
) -> tuple[Path | None, str]:
    """(model path or None, where it came from: flag, NID_MODEL, config ``key`` or the
    user folder)."""
    if flag:
        return Path(flag), "--model"
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return Path(env), ENV_VAR
    if configured:
        return Path(configured), key
    models = user_models()
    if models:
        return models[0], str(user_model_dir())
    return None, ""


def describe_models() -> list[str]:
    """``nid info --models``: the per-user models and how to add one."""
    folder = user_model_dir()
    lines = [f"segmentation models in {folder}:"]
    models = user_models()
    for path in models:
        size = path.stat().st_size / 1e6
        lines.append(f"  {path.name}  {size:.1f} MB  sha256 {sha256_file(path)[:12]}")
    if not models:
        lines.append("  (none)")
    env = os.environ.get(ENV_VAR, "").strip()
    lines += [
        f"{ENV_VAR}: {env or '(not set)'}",
        "nid preprocess uses --model FILE, else NID_MODEL, else preprocess.yolo.model, else the "
        "first model of that folder.",
        "To add one: export an Ultralytics YOLO-seg model to ONNX (yolo export "
        f"model=yolov8n-seg.pt format=onnx) and copy the .onnx into {folder}. nidtools never "
        "downloads weights.",
    ]
    return lines


def choose_model(config, flag: str | None, segmenter_given: bool) -> str:
    """Settle ``config.preprocess``'s segmentation model before preprocessing, and say
    where it came from (``--model``, ``NID_MODEL``, the config key, the user folder;
    empty when the segmenter takes no model or none was found).

    With a segmenter that takes a model (``yolo``; its backend says so), the model is
    looked up as the module says and written into its settings (so the artifact records
    the file used). If none is found: an error when that segmenter was asked for by name,
    else segmentation is switched off with one warning.

    Raises:
        ConfigError: the segmenter was given by name and no model is found.
    """
    from nidtools.preprocess.segmenter import backend, segmenter_settings, set_backend_key

    pcfg = config.preprocess
    name = pcfg.segmenter
    if not backend(name).takes_model:
        return ""
    key = f"preprocess.{name}.model"
    path, source = find_model(flag, segmenter_settings(pcfg, name).model, key)
    if path is not None:
        set_backend_key(pcfg, name, "model", str(path))
        return source
    if segmenter_given:
        raise ConfigError(
            f"segmenter {name!r} needs a model: pass --model FILE, set {ENV_VAR}, or copy an "
            f"Ultralytics YOLO-seg ONNX export into {user_model_dir()} (`nid info --models`)"
        )
    pcfg.segmenter = "none"
    log.warning(
        "no segmentation model found (--model, %s, %s, %s): preprocessing "
        "without segmentation; movers will be found by slam's motion masks only. "
        "`nid info --models` says how to add a model",
        ENV_VAR,
        key,
        user_model_dir(),
    )
    return ""


def model_segmenter(config) -> str:
    """The segmenter ``--model`` is for: the configured one if it takes a model, else
    the first backend that does (``yolo``)."""
    from nidtools.preprocess.segmenter import BACKENDS, backend

    if backend(config.preprocess.segmenter).takes_model:
        return config.preprocess.segmenter
    return next(name for name in BACKENDS if backend(name).takes_model)
