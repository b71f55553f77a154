"""``ckpt.pt``: the slam stage's state, written atomically, versioned, tied to its input.

A checkpoint holds the system state (:class:`SystemState`), the resolved config that
made it, the output-frame anchor and a fingerprint of the frames file, so that
``--resume`` refuses a checkpoint of another sequence or slam config, and
``extract-mesh`` can rebuild the map alone. It is read with ``weights_only=True``:
only tensors and plain data, never pickled objects.

Layout (a ``torch.save`` dict; arrays are CPU tensors, poses (4, 4) float64
camera-to-world in the slam world frame unless said otherwise):

=======================  =====================================================
key                      meaning
=======================  =====================================================
``format``               ``nidtools.slam-checkpoint``
``format_version``       :data:`CKPT_VERSION`
``nidtools_version``     the version that wrote it
``config_yaml``          the resolved config (every stage's section)
``frames_fingerprint``   :func:`frames_fingerprint` of the frames file
``frames_path``          where that file was, relative to the checkpoint's
                         folder (older checkpoints: as given to ``nid slam``)
``frames_path_absolute`` where that file was, absolute (absent in older ones)
``camera``               the pinhole intrinsics slam used (``PinholeCamera.to_dict``)
``T_out_world``          (4, 4) f64: slam world -> output (ground-truth) frame
``state``                the system state, below
=======================  =====================================================

``state`` (:func:`encode_state` / :func:`decode_state`):

=========================  ===================================================
key                        meaning
=========================  ===================================================
``map``                    the map's state dict (None before the first frame)
``map_geometry``           its shape: :meth:`SceneMap.describe
                           <nidtools.slam.mapping.maps.base.SceneMap.describe>` of the
                           ``slam.map.kind`` in ``config_yaml``
``optimizer``              the mapping optimiser's state dict (or None)
``map_rng``                numpy bit-generator state of the mapping side
``map_generator``          torch generator state (u8 tensor) of the mapping side
``keyframes``              list of dicts: ``frame`` (its index in the frames
                           file), ``timestamp_s``, ``dynamic_share``,
                           ``dynamic`` (its mask, segmenter and motion parts,
                           bit-packed: :func:`pack_mask`; None: none),
                           ``voxels`` ((K,) i64 coverage keys), ``T_world_cam``.
                           Its pixels are not stored: they are the frame's in
                           the fingerprinted frames file (:func:`keyframe_pixels`;
                           version 2 stored ``color_rgb`` and ``depth_m``, 2.4 MB
                           a keyframe at 640x480: docs/decisions/
                           2026-12-25-checkpoint-keyframes.md)
``poses``                  frame index -> ``T_world_cam``, every tracked frame
                           (what ``traj.txt`` holds, before ``T_out_world``)
``frame_refs``             frame index -> (keyframe index, ``T_kf_frame``)
``edges``                  pose-graph edges: (i, j, ``T_i_j``, (6, 6) information)
``last_tracked``           the last tracked frame's index (or None)
``view_depths``            frame index -> its depth (f16, metres) subsampled by
``view_depth_stride``      this (for extract-mesh's visibility culling)
``tracker``                ``ref_keyframe``, ``prev`` (last pose or None),
                           ``velocity`` (constant-velocity model, (4, 4)),
                           ``prev_timestamp_s`` (of ``prev``), ``velocity_gap_s``
                           (the seconds ``velocity`` spans), ``lost_run`` (frames
                           lost in a row; these three absent in older checkpoints)
``last_keyframe_frame``    frame index of the newest keyframe (-1: none)
``next_frame``             where a resumed run starts
``map_rounds``             mapping rounds sent so far
``finalized``              whether the after-the-last-frame mapping pass ran
``bundle``                 the bundle adjustment's landmarks (``slam.bundle``):
                           ``landmark_ids`` (per keyframe, (N,) i64 landmark of
                           each feature, -1 none), ``points_world`` ((L, 3) f64),
                           ``finalized``; None without one (and in older ones)
``rng``                    numpy bit-generator state of tracking
``torch_generator``        torch generator state of tracking
=========================  ===================================================
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from nidtools import __version__
from nidtools.artifacts.base import atomic_output, check_format, reference, resolve_reference
from nidtools.artifacts.frames import FramesReader
from nidtools.camera import PinholeCamera
from nidtools.config import Config, config_from_yaml, config_to_yaml, to_dict
from nidtools.errors import ArtifactError, ConfigError
from nidtools.paths import refuse_special
from nidtools.slam.alignment.frame_depth import static_depth
from nidtools.slam.graph.bundle import BundleState
from nidtools.slam.graph.keyframes import Keyframe
from nidtools.slam.graph.posegraph import Edge
from nidtools.slam.mapping.maps import MAP_KINDS, SceneMap, map_class, restore_map, with_map_config
from nidtools.slam.state import MAP_STATE_KEYS, SystemState
from nidtools.slam.tracking.motion_model import TrackerState

CKPT_FORMAT = "nidtools.slam-checkpoint"
CKPT_VERSION = 3
"""3: keyframes by frame index, their masks bit-packed (pixels from the frames file).
2: poses relative to keyframes, the pose graph's edges, the map's own generators.
Version 1 is still read by extract-mesh and info, but cannot be resumed."""
RESUMABLE_VERSION = 2

#: slam config keys that may differ between a checkpoint and a resumed run.
RESUMABLE_DIFFERENCES = {"checkpoint_every", "threads", "pace"}


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(a.copy())  # a copy: the live arrays may change after saving


def pack_mask(mask: np.ndarray) -> torch.Tensor:
    """(H, W) bool -> (2 + ceil(H * W / 8),) int64-headed u8: height, width, then the bits
    (``np.packbits``, row-major): an eighth of the bool array's bytes."""
    H, W = mask.shape
    header = np.array([H, W], dtype=">u4").view(np.uint8)
    return torch.from_numpy(np.concatenate([header, np.packbits(mask.ravel())]))


def unpack_mask(packed: torch.Tensor) -> np.ndarray:
    """The inverse of :func:`pack_mask`."""
    raw = packed.numpy()
    H, W = (int(x) for x in raw[:8].view(">u4"))
    return np.unpackbits(raw[8:], count=H * W).astype(bool).reshape(H, W)


KeyframePixels = Callable[[int, "np.ndarray | None"], tuple[np.ndarray, np.ndarray]]
"""Frame index, its dynamic mask (or None) -> the keyframe's ``color_rgb`` and ``depth_m``
(:func:`keyframe_pixels`)."""


def keyframe_pixels(reader: FramesReader) -> KeyframePixels:
    """A keyframe's pixels from the frames file it was made from: its colour, and its
    depth as tracking left it (measured, the mask's pixels 0: :class:`FrameInputs
    <nidtools.slam.tracking.tracker.FrameInputs>`), the same arrays bit for bit."""

    def pixels(index: int, dynamic: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        frame = reader.read(index, raw=False)
        return frame.color_rgb, static_depth(frame.depth_m, dynamic)

    return pixels


def encode_state(s: SystemState) -> dict:
    """The checkpoint's ``state`` entry (tensors and plain data) of a system state."""
    return {
        **{k: s.map[k] for k in MAP_STATE_KEYS},
        "keyframes": [
            {
                "frame": k.frame,
                "timestamp_s": k.timestamp_s,
                "dynamic_share": k.dynamic_share,
                "dynamic": None if k.dynamic is None else pack_mask(k.dynamic),
                "voxels": _t(k.voxels),
                "T_world_cam": _t(k.T_world_cam),
            }
            for k in s.keyframes
        ],
        "poses": {i: _t(T) for i, T in s.poses.items()},
        "frame_refs": {i: (k, _t(T)) for i, (k, T) in s.frame_refs.items()},
        "edges": [(e.i, e.j, _t(e.T_i_j), _t(e.information)) for e in s.edges],
        "last_tracked": s.last_tracked,
        "view_depths": {i: _t(d) for i, d in s.view_depths.items()},
        "view_depth_stride": s.view_depth_stride,
        "tracker": {
            "ref_keyframe": s.tracker.ref_keyframe,
            "prev": None if s.tracker.prev is None else _t(s.tracker.prev),
            "velocity": _t(s.tracker.velocity),
            "prev_timestamp_s": s.tracker.prev_timestamp_s,
            "velocity_gap_s": s.tracker.velocity_gap_s,
            "lost_run": s.tracker.lost_run,
        },
        "last_keyframe_frame": s.last_keyframe_frame,
        "next_frame": s.next_frame,
        "map_rounds": s.map_rounds,
        "finalized": s.finalized,
        "rng": s.rng,
        "torch_generator": s.torch_generator,
        "bundle": None
        if s.bundle is None
        else {
            "landmark_ids": [_t(ids) for ids in s.bundle.landmark_ids],
            "points_world": _t(s.bundle.points_world),
            "finalized": s.bundle.finalized,
        },
    }


def _decode_mask(stored: torch.Tensor | None) -> np.ndarray | None:
    """A keyframe's stored mask: bit-packed (version 3), the bool array itself (2), None."""
    if stored is None:
        return None
    return unpack_mask(stored) if stored.dtype == torch.uint8 else stored.numpy()


def _decode_keyframe(k: dict, pixels: KeyframePixels | None) -> Keyframe:
    """A stored keyframe; its pixels from ``pixels`` (version 3) or as stored (2)."""
    dynamic = _decode_mask(k["dynamic"])
    if "color_rgb" in k:
        color_rgb, depth_m = k["color_rgb"].numpy(), k["depth_m"].numpy()
    elif pixels is None:
        raise ValueError("keyframes stored by frame index need their frames file's pixels")
    else:
        color_rgb, depth_m = pixels(int(k["frame"]), dynamic)
    kf = Keyframe(
        k["frame"],
        k["timestamp_s"],
        color_rgb,
        depth_m,
        k["T_world_cam"].numpy(),
        k["dynamic_share"],
        dynamic,
    )
    kf.voxels = k["voxels"].numpy()
    return kf


def _decode_poses(poses: dict) -> dict[int, np.ndarray]:
    return {int(i): T.numpy() for i, T in poses.items()}


def decode_state(state: dict, pixels: KeyframePixels | None) -> SystemState:
    """The inverse of :func:`encode_state` (for a resumable version's ``state``), the
    keyframes' pixels from ``pixels`` (:func:`keyframe_pixels` of the frames file the
    checkpoint's fingerprint names)."""
    tr = state["tracker"]
    return SystemState(
        map={k: state[k] for k in MAP_STATE_KEYS},
        keyframes=[_decode_keyframe(k, pixels) for k in state["keyframes"]],
        poses=_decode_poses(state["poses"]),
        frame_refs={int(i): (int(k), T.numpy()) for i, (k, T) in state["frame_refs"].items()},
        edges=[Edge(int(i), int(j), T.numpy(), info.numpy()) for i, j, T, info in state["edges"]],
        last_tracked=state["last_tracked"],
        view_depths={int(i): d.numpy() for i, d in state["view_depths"].items()},
        view_depth_stride=int(state.get("view_depth_stride", 8)),
        tracker=TrackerState(
            int(tr["ref_keyframe"]),
            None if tr["prev"] is None else tr["prev"].numpy(),
            tr["velocity"].numpy(),
            tr.get("prev_timestamp_s"),
            tr.get("velocity_gap_s"),
            int(tr.get("lost_run", 0)),
        ),
        last_keyframe_frame=state["last_keyframe_frame"],
        next_frame=state["next_frame"],
        map_rounds=state["map_rounds"],
        finalized=bool(state["finalized"]),
        rng=state["rng"],
        torch_generator=state["torch_generator"],
        bundle=_decode_bundle(state.get("bundle")),
    )


def _decode_bundle(b: dict | None) -> BundleState | None:
    if b is None:
        return None
    return BundleState(
        [ids.numpy() for ids in b["landmark_ids"]],
        b["points_world"].numpy(),
        bool(b["finalized"]),
    )


def frames_fingerprint(
    timestamps_s: np.ndarray,
    n_frames: int,
    width: int,
    height: int,
    content_hashes: np.ndarray | None = None,
) -> str:
    """Identity of a frames file's sequence: its timestamps, image size and (where the
    file has them) every frame's content hash, so another sequence of the same length,
    rate and size, or the same one preprocessed otherwise, does not pass for it."""
    h = hashlib.sha256()
    h.update(np.asarray(timestamps_s, dtype=np.float64).tobytes())
    h.update(f"{n_frames}x{width}x{height}".encode())
    if content_hashes is not None:
        h.update(np.ascontiguousarray(content_hashes, dtype=np.uint8).tobytes())
    return h.hexdigest()


def reader_fingerprint(reader: FramesReader) -> str:
    """:func:`frames_fingerprint` of an open frames file."""
    cam = reader.camera
    return frames_fingerprint(
        reader.timestamps_s, len(reader), cam.width, cam.height, reader.content_hashes
    )


def save_checkpoint(
    path: Path,
    state: SystemState,
    config: Config,
    fingerprint: str,
    T_out_world: np.ndarray,
    frames_path: Path,
    camera: PinholeCamera,
) -> None:
    payload = {
        "camera": camera.to_dict(),
        "format": CKPT_FORMAT,
        "format_version": CKPT_VERSION,
        "nidtools_version": __version__,
        "config_yaml": config_to_yaml(config),
        "frames_fingerprint": fingerprint,
        "frames_path": reference(frames_path, Path(path).parent),
        "frames_path_absolute": str(Path(frames_path).absolute()),
        "T_out_world": torch.from_numpy(np.asarray(T_out_world, dtype=np.float64).copy()),
        "state": encode_state(state),
    }
    # Serialised in memory first, then written with a plain write: a full disk is then
    # an OSError (ENOSPC) that atomic_output reports, not torch's opaque RuntimeError.
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    # The view is released however the write ends: left exported in a failed write, it
    # crashed CPython 3.12.1's collector (gh-111049) and warns on 3.13.
    with atomic_output(Path(path)) as tmp, buffer.getbuffer() as view:
        tmp.write_bytes(view)


def _check_archive(path: Path) -> None:
    """Refuse a checkpoint whose bytes are not what was written: torch's zip archive
    keeps a CRC-32 of every member, which ``torch.load`` does not check (about 0.1 s
    per 100 MB)."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ArtifactError(f"{path} is not a readable nidtools checkpoint ({exc})") from None
    if bad is not None:
        raise ArtifactError(
            f"{path} is corrupted: its member {bad} fails its CRC check (a damaged copy or "
            "disk); use another checkpoint or run slam afresh"
        )


def load_checkpoint(path: Path, mmap: bool = False) -> dict[str, Any]:
    """The checkpoint's payload; refuses foreign, newer and unreadable files.

    ``mmap``: tensors are views of the file, read from disk only where used (what reads
    only the map, as ``extract-mesh`` does, leaves the optimiser's state on disk)."""
    path = Path(path)
    refuse_special(path, "checkpoint", ArtifactError)
    if not path.is_file():
        raise ArtifactError(f"checkpoint {path} does not exist")
    _check_archive(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as exc:  # torch raises many kinds on junk
        raise ArtifactError(
            f"{path} is not a readable nidtools checkpoint ({type(exc).__name__})"
        ) from None
    if not isinstance(payload, dict):
        raise ArtifactError(f"{path} is not a nidtools checkpoint")
    check_format(
        path, payload.get("format"), payload.get("format_version"), CKPT_FORMAT, CKPT_VERSION
    )
    _check_payload(path, payload)
    return payload


def _check_payload(path: Path, payload: dict[str, Any]) -> None:
    """Refuse a checkpoint whose parts are not of the kinds :func:`save_checkpoint`
    writes (a CRC-valid archive can still hold a list for the config, no state, a 3x3
    ``T_out_world`` or a NaN focal length: each raised deep inside info, extract-mesh or
    a resume)."""

    def bad(what: str) -> ArtifactError:
        return ArtifactError(f"{path} is not a usable nidtools checkpoint: {what}")

    if not isinstance(payload.get("config_yaml"), str):
        raise bad("its config is not a YAML text")
    try:
        config_from_yaml(payload["config_yaml"])
    except ConfigError as exc:
        raise bad(str(exc)) from None
    state = payload.get("state")
    if not isinstance(state, dict):
        raise bad("it holds no run state")
    missing = [k for k in ("next_frame", "poses", "keyframes", "map") if k not in state]
    if missing:
        raise bad(f"its state lacks {', '.join(missing)}")
    if not isinstance(state["keyframes"], list):
        raise bad("its keyframes are not a list")
    T = payload.get("T_out_world")
    if not isinstance(T, torch.Tensor) or tuple(T.shape) != (4, 4) or not torch.isfinite(T).all():
        raise bad("T_out_world is not a finite 4x4 matrix")
    try:
        PinholeCamera.from_dict(payload.get("camera") or {})
    except ConfigError as exc:
        raise bad(str(exc)) from None
    if not isinstance(payload.get("frames_fingerprint"), str):
        raise bad("it names no frames fingerprint")


class SlamCheckpoint:
    """A ``ckpt.pt`` as the stages after slam read it (``extract-mesh``, ``info``,
    ``view``): checked once (:func:`load_checkpoint`), each part decoded when asked for,
    in numpy and the checkpoint's own conventions (poses camera-to-world in the slam
    world; :attr:`T_out_world` takes them to ``traj.txt``'s frame)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.payload = load_checkpoint(self.path, mmap=True)
        self._state: dict[str, Any] = self.payload["state"]

    # ------------------------------------------------------------- about it
    @property
    def format_line(self) -> str:
        p = self.payload
        return (
            f"{p['format']} v{p['format_version']}, "
            f"written by nidtools {p.get('nidtools_version', '?')}"
        )

    @property
    def config_yaml(self) -> str:
        """The resolved config that made it, as stored."""
        return str(self.payload["config_yaml"])

    def config(self) -> Config:
        """That config, parsed, with its map section resolved to the map's kind."""
        return with_map_config(config_from_yaml(self.config_yaml))

    @property
    def map_kind(self) -> str:
        """The stored ``slam.map.kind`` (read as plain YAML: known to this nidtools or not)."""
        stored = yaml.safe_load(self.config_yaml) or {}
        return str(((stored.get("slam") or {}).get("map") or {}).get("kind", "grids"))

    @property
    def camera(self) -> PinholeCamera:
        return PinholeCamera.from_dict(self.payload["camera"])

    @property
    def T_out_world(self) -> np.ndarray:
        """(4, 4) float64: slam world -> output (ground-truth) frame."""
        return self.payload["T_out_world"].numpy()

    def frames_path(self) -> Path | None:
        """Where its ``frames.h5`` is now (:func:`checkpoint_frames`), or None."""
        return checkpoint_frames(self.payload, self.path)

    @property
    def stored_frames_path(self) -> str:
        """The frames file as the checkpoint names it (relative to its folder)."""
        return str(self.payload.get("frames_path", "?"))

    # ------------------------------------------------------------- the run
    @property
    def next_frame(self) -> int:
        return int(self._state["next_frame"])

    @property
    def n_keyframes(self) -> int:
        return len(self._state["keyframes"])

    def poses(self) -> dict[int, np.ndarray]:
        """Frame index -> ``T_world_cam`` (4, 4) of every tracked frame."""
        return _decode_poses(self._state["poses"])

    def check_frames(self, reader: FramesReader) -> None:
        """ArtifactError unless ``reader`` is the frames file this checkpoint was made from
        (its fingerprint: timestamps, image size, content hashes)."""
        if reader_fingerprint(reader) != self.payload["frames_fingerprint"]:
            raise ArtifactError(
                f"{reader.path} is not the frames file {self.path} was made from "
                f"({self.stored_frames_path})"
            )

    def keyframes(self, reader: FramesReader | None) -> list[Keyframe]:
        """Its keyframes, their pixels from ``reader`` (its frames file; None: a version 2
        checkpoint's own)."""
        if reader is not None:
            self.check_frames(reader)
        pixels = None if reader is None else keyframe_pixels(reader)
        return [_decode_keyframe(k, pixels) for k in self._state["keyframes"]]

    def keyframe_masks(self) -> dict[int, np.ndarray | None]:
        """Keyframe frame index -> its (H, W) bool dynamic mask (segmenter and motion
        masks; None: nothing masked), without reading any pixels."""
        out: dict[int, np.ndarray | None] = {}
        for k in self._state["keyframes"]:
            out[int(k["frame"])] = _decode_mask(k["dynamic"])
        return out

    def view_depths(self) -> tuple[dict[int, np.ndarray], int]:
        """Frame index -> its depth (float16 metres, subsampled), and the subsampling."""
        depths = {int(i): d.numpy() for i, d in self._state["view_depths"].items()}
        return depths, int(self._state.get("view_depth_stride", 8))

    # ------------------------------------------------------------- the map
    @property
    def has_map(self) -> bool:
        return self._state["map"] is not None

    def map_summary(self) -> str | None:
        """A line on the stored map (its kind's :meth:`~SceneMap.summary`), None if none."""
        geometry = self._state.get("map_geometry")
        if not geometry:
            return None
        kind = self.map_kind
        if kind not in MAP_KINDS:
            return f"map ({kind}): a kind this nidtools does not know"
        return f"map ({kind}): {map_class(kind).summary(geometry)}"

    def scene_map(self) -> SceneMap:
        """The learnt map, rebuilt (in eval mode); ArtifactError if it holds none."""
        if not self.has_map:
            raise ArtifactError(f"{self.path} holds no map yet (no frame was tracked)")
        cfg = self.config().slam.map
        try:
            return restore_map(cfg, self._state["map_geometry"], self._state["map"]).eval()
        except (RuntimeError, KeyError, TypeError, ValueError) as exc:  # torch: "size mismatch"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ArtifactError(
                f"{self.path}: its map does not fit its own config ({first[:300]})"
            ) from None


def checkpoint_frames(payload: dict[str, Any], path: Path) -> Path | None:
    """The ``frames.h5`` the checkpoint at ``path`` was made from, where it is now:
    relative to the checkpoint's folder, else where it was (None if it is neither)."""
    return resolve_reference(
        Path(path).parent, payload.get("frames_path"), payload.get("frames_path_absolute")
    )


def slam_config_differences(stored_yaml: str, config: Config) -> list[str]:
    """Dotted ``slam.*`` keys whose values differ (beyond the resumable ones); only the
    slam section is compared: the frames' fingerprint already pins what preprocess made.

    Keys added since the checkpoint was written count as their defaults (a new key's
    default keeps the old behaviour); a stored config this version cannot parse is
    compared as written."""
    try:
        stored = to_dict(with_map_config(config_from_yaml(stored_yaml)))
    except ConfigError:
        stored = yaml.safe_load(stored_yaml) or {}
    try:
        now = to_dict(with_map_config(config))
    except ConfigError:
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
