"""``frames.h5``: the preprocess stage's output and the slam stage's input.

Layout (HDF5; every per-frame dataset is chunked one frame per chunk and gzip
compressed, so a reader streams frames without loading the file):

======================  ==================  ============================================
dataset                 shape, dtype        meaning
======================  ==================  ============================================
``color``               (N, H, W, 3) u8     RGB, undistorted when the camera had distortion;
                                            row-differenced (below)
``depth_raw``           (N, H, W) u16/f32   depth as read (0 = invalid): units of
                                            ``units_per_metre`` (below), else metres
``depth``               (N, H, W) u16/f32   revised depth (paper, Method A), the same
``mask_raw``            (N, H, W) u8        1 where the segmenter marked a dynamic object
``mask``                (N, H, W) u8        the depth-refined dynamic mask
``timestamp_s``         (N,) f64            seconds
``T_world_cam``         (N, 4, 4) f64       ground-truth camera-to-world; NaN where none
``name``                (N,) str            colour file stem (keys external masks)
``detections``          (M,) compound       every detection: frame, class, confidence, box
``content_hash``        (N, 16) u8          BLAKE2b of the frame's colour, revised depth
                                            and refined mask as stored (what slam reads):
                                            checkpoints name the frames by it; absent in
                                            files written before it
``gt_timestamp_s``      (G,) f64            the ground-truth file's own rows (TUM, as
``gt_T_world_cam``      (G, 4, 4) f64       ``nid evaluate`` reads them) within 1 s of the
                                            frames; absent without one or in older files
======================  ==================  ============================================

How images are stored (format 2; :class:`FramesReader` undoes both, and any HDF5 reader
can with one line each):

* ``color`` with the attribute ``predictor = "up"`` holds each row minus the row above
  (mod 256, the first row as is: PNG's *Up* filter), so deflate finds what PNG finds:
  ``rgb = numpy.cumsum(stored, axis=0, dtype=numpy.uint8)``. A TUM frame deflates to 56%
  instead of 76%; undoing it costs 1.2 ms.
* ``depth_raw`` and ``depth`` with the attribute ``units_per_metre`` (the dataset's own
  depth scale, TUM 5000) are the sensor's uint16 values, exactly as its PNGs held them:
  ``metres = stored.astype(float32) * float32(1 / units_per_metre)``, bit for bit what
  the dataset reader made. Without the attribute (files of format 1, inpainted depth)
  they are float32 metres.

fr1/rpy first 200: 238 MB in format 1 (2.2x its PNGs), 139 MB in format 2 (1.29x);
see ``docs/decisions/2026-12-25-frames-size.md`` for read times.

Root attributes: ``format`` (= ``nidtools.frames``), ``format_version``,
``nidtools_version``, ``created_utc``, ``config_yaml`` (the resolved config),
``package_versions`` (JSON), ``model_sha256`` / ``model_path`` (empty without a
network), ``class_names`` (JSON list, the segmenter's classes),
``dataset_dir``, ``layout``, ``num_frames``. Group ``camera`` holds the intrinsics of
the stored images as attributes (``width height fx fy cx cy``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import zlib
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import yaml

from nidtools import __version__
from nidtools.artifacts.base import AtomicFile, check_format, package_versions, write_error
from nidtools.camera import PinholeCamera
from nidtools.errors import ArtifactError
from nidtools.geometry import check_shape
from nidtools.paths import refuse_special
from nidtools.threads import helper_pool
from nidtools.trajectory import Trajectory

FRAMES_FORMAT = "nidtools.frames"
FRAMES_VERSION = 2

#: One row per detection; ``box_xyxy`` in pixels of the stored (undistorted) image.
DETECTION_DTYPE = np.dtype(
    [
        ("frame", "<i4"),
        ("class_id", "<i2"),
        ("confidence", "<f4"),
        ("box_xyxy", "<f4", (4,)),
        ("dynamic", "u1"),
    ]
)

_PER_FRAME = ("color", "depth_raw", "depth", "mask_raw", "mask")


@dataclass
class PreprocessedFrame:
    """One frame as the slam stage sees it.

    Attributes:
        index: position in the artifact (0-based).
        timestamp_s: seconds.
        name: colour file stem of the source frame.
        color_rgb: (H, W, 3) uint8 RGB.
        depth_raw_m: (H, W) float32 metres as read, 0 = invalid (None: not read, see
            :meth:`FramesReader.read`).
        depth_m: (H, W) float32 revised depth, metres, 0 = invalid.
        mask_raw: (H, W) bool, the segmenter's dynamic mask (None: not read).
        mask: (H, W) bool, the refined dynamic mask (True = dynamic).
        T_world_cam: (4, 4) float64 ground-truth camera-to-world, or None.
        detections: (K,) structured array of :data:`DETECTION_DTYPE`.
    """

    index: int
    timestamp_s: float
    name: str
    color_rgb: np.ndarray
    depth_raw_m: np.ndarray | None
    depth_m: np.ndarray
    mask_raw: np.ndarray | None
    mask: np.ndarray
    T_world_cam: np.ndarray | None
    detections: np.ndarray


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


HASHED = ("color", "depth", "mask")
"""What a frame's content hash covers: what slam reads."""

RAW_ABOVE = 0.9
"""A chunk deflate keeps more than this share of is stored undeflated: it saves little
and reading it costs a memory copy instead of an inflate (noise-like images; a
camera's row-differenced colour deflates to 50-60%)."""

COLOR_PREDICTOR = "up"
"""The ``predictor`` attribute of a row-differenced ``color`` dataset (module docstring)."""


def predict_rows(image: np.ndarray) -> np.ndarray:
    """(H, ...) uint8: each row minus the row above, mod 256 (PNG's Up filter)."""
    out = image.copy()
    np.subtract(image[1:], image[:-1], out=out[1:])
    return out


def unpredict_rows(stored: np.ndarray) -> np.ndarray:
    """The inverse of :func:`predict_rows`, in place (a running sum down the rows; one
    vector add per row, 1.2 ms for 640x480x3 against 3.1 for ``numpy.cumsum``)."""
    for y in range(1, stored.shape[0]):
        np.add(stored[y - 1], stored[y], out=stored[y])
    return stored


def quantise_depth(depth_m: np.ndarray, units_per_m: float, what: str) -> np.ndarray:
    """(H, W) uint16 sensor units of a depth in metres that came from them.

    Raises:
        ArtifactError: a value is not exactly ``k / units_per_m`` for a uint16 ``k``
            (so the file would not give it back bit for bit).
    """
    units = np.rint(depth_m.astype(np.float64) * units_per_m)
    ok = np.isfinite(units) & (units >= 0) & (units <= 65535)
    q = np.where(ok, units, 0).astype(np.uint16)
    if not ok.all() or not np.array_equal(metres_of(q, units_per_m), depth_m):
        raise ArtifactError(f"{what} is not in whole units of 1/{units_per_m:g} m")
    return q


def metres_of(stored: np.ndarray, units_per_m: float) -> np.ndarray:
    """float32 metres of uint16 depth units, as :func:`nidtools.imageio.read_depth`."""
    return stored.astype(np.float32) * np.float32(1.0 / units_per_m)


def content_hash(images: dict[str, np.ndarray]) -> np.ndarray:
    """(16,) uint8 BLAKE2b digest of a frame's :data:`HASHED` images (C-contiguous, as
    stored)."""
    h = hashlib.blake2b(digest_size=16)
    for name in HASHED:
        h.update(np.ascontiguousarray(images[name]).tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8)


class FramesWriter:
    """Streams frames into a new ``frames.h5``; the file appears only on :meth:`commit`.

    Use as a context manager: leaving the block normally commits (atomic rename),
    an exception discards the temporary file and leaves any earlier file untouched.

    Per-frame images are deflate-compressed on worker threads (``zlib`` releases the
    GIL, so this overlaps the caller's work) and stored with HDF5 direct chunk
    writes; the file is an ordinary gzip-filtered HDF5 that any reader decodes. A chunk
    that deflate does not halve is stored as it is, its filter mask saying so (HDF5's
    own per-chunk mechanism, read by any reader): a camera's colour deflates to 72-83%
    (fr1/rpy, the synthetic rooms), and inflating it took 4.7 of a frame's 7.8 ms read
    (:data:`RAW_ABOVE`).
    At most ``_MAX_PENDING`` frames wait for their compression, so memory stays flat;
    ``workers`` compression threads (0: compressed in the caller, no thread started;
    :func:`nidtools.threads.helper_threads` gives a stage's share).
    """

    _MAX_PENDING = 3

    def __init__(
        self,
        path: Path,
        camera: PinholeCamera,
        attrs: dict[str, Any],
        compression: int = 1,
        expected_frames: int = 0,
        workers: int = 2,
        depth_units_per_m: float | None = None,
    ):
        self.path = Path(path)
        self.camera = camera
        self.depth_units_per_m = depth_units_per_m
        """Store depth as uint16 units of this many per metre (the dataset's depth
        scale: every value must be a whole unit), or as float32 metres (None)."""
        self.compression = int(compression)
        if not 0 <= self.compression <= 9:
            raise ArtifactError(f"compression level must be 0-9, got {compression}")
        self._atomic = AtomicFile(self.path)
        try:
            self._h5 = h5py.File(self._atomic.tmp_path, "w")
        except OSError as exc:
            self._atomic.discard()
            raise ArtifactError(f"cannot create {self.path}: {exc}") from None
        self._n = 0
        self._n_det = 0
        self._closed = False
        self._pending: deque = deque()
        self._pool = helper_pool(workers, "nid-deflate")
        try:
            self._create_layout(attrs, expected_frames)
        except BaseException:
            self.discard()
            raise

    def _create_layout(self, attrs: dict[str, Any], expected_frames: int) -> None:
        camera = self.camera
        H, W = camera.height, camera.width
        gz = (
            {"compression": "gzip", "compression_opts": self.compression}
            if self.compression
            else {}
        )
        n0 = max(int(expected_frames), 0)
        depth_dtype = np.float32 if self.depth_units_per_m is None else np.uint16
        for name, shape, dtype in (
            ("color", (H, W, 3), np.uint8),
            # No shuffle filter: on quantised sensor depth plain deflate is both
            # smaller (~10% of raw) and faster than shuffle + deflate (~20%).
            ("depth_raw", (H, W), depth_dtype),
            ("depth", (H, W), depth_dtype),
            ("mask_raw", (H, W), np.uint8),
            ("mask", (H, W), np.uint8),
        ):
            self._h5.create_dataset(
                name,
                shape=(n0, *shape),
                maxshape=(None, *shape),
                dtype=dtype,
                chunks=(1, *shape),
                **gz,
            )
        if self.compression:
            self._h5["color"].attrs["predictor"] = COLOR_PREDICTOR
        if self.depth_units_per_m is not None:
            for name in ("depth_raw", "depth"):
                self._h5[name].attrs["units_per_metre"] = float(self.depth_units_per_m)
        self._h5.create_dataset(
            "timestamp_s", shape=(n0,), maxshape=(None,), dtype=np.float64, chunks=(1024,)
        )
        self._h5.create_dataset(
            "T_world_cam",
            shape=(n0, 4, 4),
            maxshape=(None, 4, 4),
            dtype=np.float64,
            chunks=(256, 4, 4),
        )
        self._h5.create_dataset(
            "name", shape=(n0,), maxshape=(None,), dtype=h5py.string_dtype(), chunks=(1024,)
        )
        self._h5.create_dataset(
            "detections", shape=(0,), maxshape=(None,), dtype=DETECTION_DTYPE, chunks=(1024,)
        )
        self._h5.create_dataset(
            "content_hash", shape=(n0, 16), maxshape=(None, 16), dtype=np.uint8, chunks=(1024, 16)
        )
        cam = self._h5.create_group("camera")
        for key, value in camera.to_dict().items():
            cam.attrs[key] = value if key != "distortion" else np.asarray(value, dtype=np.float64)
        root = self._h5.attrs
        root["format"] = FRAMES_FORMAT
        root["format_version"] = FRAMES_VERSION
        root["nidtools_version"] = __version__
        root["created_utc"] = _utc_now()
        root["package_versions"] = json.dumps(package_versions())
        for key, value in attrs.items():
            root[key] = value

    def append(self, frame: PreprocessedFrame) -> None:
        """Queue one frame (its ``index`` is ignored; frames are numbered in order).

        Raises:
            ArtifactError: a write failed (e.g. a full disk); the file is discarded.
        """
        try:
            self._append(frame)
        except OSError as exc:
            self.discard()
            raise write_error(self.path, exc) from None

    def _append(self, frame: PreprocessedFrame) -> None:
        if self._closed:
            raise ArtifactError(f"{self.path} is already closed")
        H, W = self.camera.height, self.camera.width
        check_shape(frame.color_rgb, (H, W, 3), "color_rgb")
        check_shape(frame.depth_m, (H, W), "depth_m")
        if frame.depth_raw_m is None or frame.mask_raw is None:
            raise ArtifactError(f"frame {frame.index} has no raw depth or mask to write")
        check_shape(frame.depth_raw_m, (H, W), "depth_raw_m")
        check_shape(frame.mask, (H, W), "mask")
        check_shape(frame.mask_raw, (H, W), "mask_raw")
        i = self._n
        h5 = self._h5
        if h5["color"].shape[0] <= i:
            grow = max(64, i // 4)
            for name in (*_PER_FRAME, "timestamp_s", "T_world_cam", "name", "content_hash"):
                h5[name].resize(i + grow, axis=0)
        images: dict[str, np.ndarray] = {
            "color": np.ascontiguousarray(frame.color_rgb, dtype=np.uint8),
            "depth_raw": np.ascontiguousarray(frame.depth_raw_m, dtype=np.float32),
            "depth": np.ascontiguousarray(frame.depth_m, dtype=np.float32),
            "mask_raw": np.ascontiguousarray(frame.mask_raw, dtype=np.uint8),
            "mask": np.ascontiguousarray(frame.mask, dtype=np.uint8),
        }
        if self.compression:
            level = self.compression
            submit = self._pool.submit
            jobs: dict[str, Future] = {
                k: submit(self._encoded, k, v, i, level) for k, v in images.items()
            }
            jobs["content_hash"] = self._pool.submit(content_hash, images)
            self._pending.append((i, jobs))
        else:
            for name, value in images.items():
                h5[name][i] = self._stored(name, value, i)
            h5["content_hash"][i] = content_hash(images)
        h5["timestamp_s"][i] = frame.timestamp_s
        h5["T_world_cam"][i] = (
            np.full((4, 4), np.nan) if frame.T_world_cam is None else frame.T_world_cam
        )
        h5["name"][i] = frame.name
        det = np.asarray(frame.detections, dtype=DETECTION_DTYPE).copy()
        if len(det):
            det["frame"] = i
            ds = h5["detections"]
            ds.resize(self._n_det + len(det), axis=0)
            ds[self._n_det :] = det
            self._n_det += len(det)
        self._n += 1
        while len(self._pending) > self._MAX_PENDING:
            self._flush_one()

    def _stored(self, name: str, image: np.ndarray, index: int) -> np.ndarray:
        """An image as its dataset stores it (module docstring)."""
        if name == "color" and self.compression:
            return predict_rows(image)
        if name.startswith("depth") and self.depth_units_per_m is not None:
            return quantise_depth(image, self.depth_units_per_m, f"frame {index}'s {name}")
        return image

    def _encoded(self, name: str, image: np.ndarray, index: int, level: int) -> tuple[bytes, int]:
        return _deflated_or_raw(self._stored(name, image, index).tobytes(), level)

    def _flush_one(self) -> None:
        i, jobs = self._pending.popleft()
        self._h5["content_hash"][i] = jobs.pop("content_hash").result()
        for name, job in jobs.items():
            ds = self._h5[name]
            data, filter_mask = job.result()
            ds.id.write_direct_chunk((i,) + (0,) * (ds.ndim - 1), data, filter_mask=filter_mask)

    def __len__(self) -> int:
        return self._n

    def set_ground_truth(self, trajectory: Trajectory) -> None:
        """Store the ground-truth file's rows (``gt_*``), which ``nid slam`` writes beside
        its trajectory and ``nid evaluate --gt frames.h5`` reads: the poses of the frames
        are interpolated, these are what the dataset's own evaluation compares with."""
        try:
            self._h5.create_dataset("gt_timestamp_s", data=trajectory.timestamps_s)
            self._h5.create_dataset("gt_T_world_cam", data=trajectory.T_world_cam)
        except OSError as exc:
            self.discard()
            raise write_error(self.path, exc) from None

    def commit(self) -> None:
        """Finish the file and move it into place (once; later calls do nothing).

        Raises:
            ArtifactError: a write failed (e.g. a full disk); the file is discarded.
        """
        try:
            self._commit()
        except OSError as exc:
            self._closed = False  # so that discard runs
            self.discard()
            raise write_error(self.path, exc) from None

    def _commit(self) -> None:
        if self._closed:
            return
        while self._pending:
            self._flush_one()
        self._pool.shutdown()
        self._closed = True
        for name in (*_PER_FRAME, "timestamp_s", "T_world_cam", "name", "content_hash"):
            self._h5[name].resize(self._n, axis=0)
        self._h5.attrs["num_frames"] = self._n
        self._h5.close()
        self._atomic.commit()

    def discard(self) -> None:
        """Drop everything written so far."""
        if self._closed:
            return
        self._closed = True
        self._pool.shutdown(cancel_futures=True)
        self._pending.clear()
        with contextlib.suppress(Exception):
            self._h5.close()
        self._atomic.discard()

    def __enter__(self) -> FramesWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def _deflated_or_raw(raw: bytes, level: int) -> tuple[bytes, int]:
    """A chunk's bytes and HDF5 filter mask: deflated (mask 0), or as they are (mask 1:
    the dataset's first filter, gzip, skipped) when deflate keeps more than
    :data:`RAW_ABOVE` of them."""
    deflated = zlib.compress(raw, level)
    return (raw, 1) if len(deflated) > RAW_ABOVE * len(raw) else (deflated, 0)


def open_h5(path: Path, what: str) -> h5py.File:
    """Open an HDF5 file for reading with a clear error; small chunk cache for streaming."""
    path = Path(path)
    refuse_special(path, what, ArtifactError)
    if not path.is_file():
        raise ArtifactError(f"{what} {path} does not exist")
    if not h5py.is_hdf5(path):
        raise ArtifactError(f"{path} is not an HDF5 file, so not a {what}")
    try:
        return h5py.File(path, "r", rdcc_nbytes=4 << 20)
    except OSError as exc:
        why = "it is truncated (an interrupted copy?)" if "truncated" in str(exc) else str(exc)
        raise ArtifactError(f"cannot open {what} {path}: {why}") from None


def _check_timestamps(path: Path, stamps_s: np.ndarray) -> None:
    """Refuse frame times slam cannot use: not finite, or going back (a NaN or 1e300
    written into ``timestamp_s`` ended in numpy's LinAlgError)."""
    bad = ~np.isfinite(stamps_s)
    if bad.any():
        k = int(np.argmax(bad))
        raise ArtifactError(f"{path}: frame {k}'s timestamp is {stamps_s[k]}, not a time")
    back = np.diff(stamps_s) < 0
    if back.any():
        k = int(np.argmax(back)) + 1
        raise ArtifactError(
            f"{path}: frame {k}'s timestamp {stamps_s[k]:.6f} s comes before frame {k - 1}'s "
            f"({stamps_s[k - 1]:.6f} s); the file was edited or damaged"
        )


def _attr_str(value: Any) -> Any:
    return value.decode() if isinstance(value, bytes) else value


class FramesReader:
    """Reads a ``frames.h5`` lazily: one frame per access, nothing else kept in memory.

    Raises:
        ArtifactError: the file is missing, not HDF5, of another format, or of a
            newer format version than this nidtools reads.
    """

    def __init__(self, path: Path, verify: bool = True):
        self.path = Path(path)
        self.verify = verify
        """Check each frame :meth:`read` gives against its stored content hash (colour,
        depth and mask): a flipped byte in a stored chunk, or depth edited to NaN, is
        refused instead of tracked. It costs 5 ms a 640x480 frame, on the thread that
        reads it (slam's prefetch thread: fr1/rpy first 200 took 38.4 s without, 38.3 s
        with it; the Bonn part 42.7 and 43.7 s)."""
        self._h5 = open_h5(self.path, "frames artifact")
        try:
            attrs = self._h5.attrs
            check_format(
                self.path,
                _attr_str(attrs.get("format")),
                attrs.get("format_version"),
                FRAMES_FORMAT,
                FRAMES_VERSION,
            )
            missing = [
                n
                for n in (*_PER_FRAME, "timestamp_s", "T_world_cam", "name", "detections", "camera")
                if n not in self._h5
            ]
            if missing:
                raise ArtifactError(
                    f"{self.path} lacks dataset(s) {', '.join(missing)}; it is incomplete"
                )
            self.camera = PinholeCamera.from_dict(
                {k: _attr_str(v) for k, v in self._h5["camera"].attrs.items()}
            )
            self.timestamps_s: np.ndarray = self._h5["timestamp_s"][:]
            _check_timestamps(self.path, self.timestamps_s)
            self.T_world_cam_gt: np.ndarray = self._h5["T_world_cam"][:]
            self._names = self._h5["name"]
            self._det = self._h5["detections"][:]
            self._det_frames = self._det["frame"]
            self._predictor = _attr_str(self._h5["color"].attrs.get("predictor", ""))
            if self._predictor not in ("", COLOR_PREDICTOR):
                raise ArtifactError(
                    f"{self.path}: colour predictor {self._predictor!r} is not one this "
                    "nidtools reads"
                )
            self._depth_units = {
                name: self._h5[name].attrs.get("units_per_metre") for name in ("depth_raw", "depth")
            }
            self.content_hashes: np.ndarray | None = (
                self._h5["content_hash"][:] if "content_hash" in self._h5 else None
            )
            """(N, 16) uint8 per-frame content hashes, or None (files that predate them)."""
        except BaseException:
            self._h5.close()
            raise

    @property
    def attrs(self) -> dict[str, Any]:
        """Root attributes (provenance), strings decoded."""
        return {k: _attr_str(v) for k, v in self._h5.attrs.items()}

    @property
    def config_dict(self) -> dict:
        """The resolved config that produced the file, as plain data."""
        return yaml.safe_load(self.attrs.get("config_yaml", "")) or {}

    @property
    def class_names(self) -> list[str]:
        return json.loads(self.attrs.get("class_names", "[]"))

    @property
    def has_gt(self) -> np.ndarray:
        """(N,) bool: frames with a ground-truth pose."""
        return np.isfinite(self.T_world_cam_gt).all(axis=(1, 2))

    def ground_truth(self) -> Trajectory | None:
        """The ground truth the frames came with: the dataset file's own rows where the
        file stores them, else the frames' (interpolated) poses; None without one."""
        if "gt_timestamp_s" in self._h5 and "gt_T_world_cam" in self._h5:
            stamps = self._h5["gt_timestamp_s"][:]
            if len(stamps):
                return Trajectory(stamps, self._h5["gt_T_world_cam"][:])
        has = self.has_gt
        if not has.any():
            return None
        return Trajectory(self.timestamps_s[has], self.T_world_cam_gt[has])

    def __len__(self) -> int:
        return len(self.timestamps_s)

    def detections(self, index: int | None = None) -> np.ndarray:
        """All detections, or those of one frame; :data:`DETECTION_DTYPE` rows."""
        return self._det if index is None else self._det[self._det_frames == index]

    def __getitem__(self, index: int) -> PreprocessedFrame:
        return self.read(index)

    def read(self, index: int, raw: bool = True) -> PreprocessedFrame:
        """Frame ``index``. ``raw=False``: only what slam reads (:data:`HASHED`; the raw
        depth and mask None), a third less to decompress (10.7 against 16.9 ms a
        640x480 frame at compression 1, measured on fr1/rpy)."""
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"frame {index} out of range for {n} frames")
        i = index % n
        pose = self.T_world_cam_gt[i]
        try:
            images = {name: self._image(name, i) for name in (_PER_FRAME if raw else HASHED)}
            name = _attr_str(self._names[i])
        except (OSError, RuntimeError) as exc:  # HDF5's own words: "Can't synchronously read"
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ArtifactError(
                f"cannot read frame {i} of {self.path}: the file is damaged or truncated "
                f"({first}); preprocess it again"
            ) from None
        if self.verify and self.content_hashes is not None:
            if not np.array_equal(content_hash(images), self.content_hashes[i]):
                raise ArtifactError(
                    f"frame {i} of {self.path} is not what was written (its content hash "
                    "differs: the file was damaged or edited); preprocess it again"
                )
        return PreprocessedFrame(
            index=i,
            timestamp_s=float(self.timestamps_s[i]),
            name=name,
            color_rgb=images["color"],
            depth_raw_m=images["depth_raw"] if raw else None,
            depth_m=images["depth"],
            mask_raw=images["mask_raw"].astype(bool) if raw else None,
            mask=images["mask"].astype(bool),
            T_world_cam=pose.copy() if np.isfinite(pose).all() else None,
            detections=self.detections(i),
        )

    def _image(self, name: str, index: int) -> np.ndarray:
        """One per-frame image as it was written (colour RGB, depth float32 metres)."""
        stored = self._h5[name][index]
        if name == "color" and self._predictor:
            return unpredict_rows(stored)
        units = self._depth_units.get(name)
        return stored if units is None else metres_of(stored, float(units))

    def read_field(self, field: str, index: int) -> np.ndarray:
        """One per-frame image (``color``, ``depth``, ``mask``, ...) of one frame, as
        :meth:`read` gives it."""
        if field not in _PER_FRAME:
            raise KeyError(f"{field!r} is not a per-frame field ({', '.join(_PER_FRAME)})")
        return self._image(field, index)

    def __iter__(self) -> Iterator[PreprocessedFrame]:
        return self.iter_frames()

    def iter_frames(
        self, start: int = 0, stop: int | None = None, step: int = 1
    ) -> Iterator[PreprocessedFrame]:
        """Stream frames ``start:stop:step``, one read per frame."""
        for i in range(*slice(start, stop, step).indices(len(self))):
            yield self[i]

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> FramesReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
