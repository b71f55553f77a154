"""``ckpt.pt``: the slam stage's state, written atomically, versioned, tied to its input.

A checkpoint holds the system state (:meth:`SlamSystem.state_dict`), the resolved
config that made it, the output-frame anchor and a fingerprint of the frames file,
so that ``--resume`` refuses a checkpoint of another sequence or config, and
``extract-mesh`` can rebuild the map alone. It is read with ``weights_only=True``:
only tensors and plain data, never pickled objects.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from nidtools import __version__
from nidtools.artifacts.base import atomic_output, check_format
from nidtools.camera import PinholeCamera
from nidtools.config import Config, config_to_yaml, to_dict
from nidtools.errors import ArtifactError

CKPT_FORMAT = "nidtools.slam-checkpoint"
CKPT_VERSION = 2
"""2: poses relative to keyframes, the pose graph's edges, the map's own generators.
Version 1 is still read by extract-mesh and info, but cannot be resumed."""
RESUMABLE_VERSION = 2

#: slam config keys that may differ between a checkpoint and a resumed run.
RESUMABLE_DIFFERENCES = {"checkpoint_every", "threads"}


def frames_fingerprint(timestamps_s: np.ndarray, n_frames: int, width: int, height: int) -> str:
    """Identity of a frames file's sequence: its timestamps and image size."""
    h = hashlib.sha256()
    h.update(np.asarray(timestamps_s, dtype=np.float64).tobytes())
    h.update(f"{n_frames}x{width}x{height}".encode())
    return h.hexdigest()


def save_checkpoint(
    path: Path,
    state: dict,
    config: Config,
    fingerprint: str,
    T_out_world: np.ndarray,
    frames_path: str,
    camera: PinholeCamera,
) -> None:
    payload = {
        "camera": camera.to_dict(),
        "format": CKPT_FORMAT,
        "format_version": CKPT_VERSION,
        "nidtools_version": __version__,
        "config_yaml": config_to_yaml(config),
        "frames_fingerprint": fingerprint,
        "frames_path": frames_path,
        "T_out_world": torch.from_numpy(np.asarray(T_out_world, dtype=np.float64).copy()),
        "state": state,
    }
    # Serialised in memory first, then written with a plain write: a full disk is then
    # an OSError (ENOSPC) that atomic_output reports, not torch's opaque RuntimeError.
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    with atomic_output(Path(path)) as tmp:
        tmp.write_bytes(buffer.getbuffer())


def load_checkpoint(path: Path) -> dict[str, Any]:
    """The checkpoint's payload; refuses foreign, newer and unreadable files."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds on junk
        raise ArtifactError(
            f"{path} is not a readable nidtools checkpoint ({type(exc).__name__})"
        ) from None
    if not isinstance(payload, dict):
        raise ArtifactError(f"{path} is not a nidtools checkpoint")
    check_format(
        path, payload.get("format"), payload.get("format_version"), CKPT_FORMAT, CKPT_VERSION
    )
    return payload


def slam_config_differences(stored_yaml: str, config: Config) -> list[str]:
    """Dotted ``slam.*`` keys whose values differ (beyond the resumable ones); only the
    slam section is compared: the frames' fingerprint already pins what preprocess made."""
    stored = yaml.safe_load(stored_yaml) or {}
    now = to_dict(config)
    diffs: list[str] = []

    def walk(a: Any, b: Any, prefix: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for key in sorted(set(a) | set(b)):
                walk(a.get(key), b.get(key), f"{prefix}.{key}" if prefix else key)
        elif a != b:
            diffs.append(prefix)

    walk(stored.get("slam", {}), now.get("slam", {}), "slam")
    return [d for d in diffs if d.split(".", 1)[1] not in RESUMABLE_DIFFERENCES]
