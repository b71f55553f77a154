"""What every artifact shares: atomic writes, format/version checks, provenance."""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import tempfile
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from nidtools.errors import ArtifactError

#: Distributions whose versions each artifact records.
_TRACKED_PACKAGES = (
    "nidtools",
    "numpy",
    "torch",
    "opencv-python-headless",
    "onnxruntime",
    "onnx",
    "h5py",
    "scipy",
    "scikit-image",
    "trimesh",
)


def current_umask() -> int:
    """This process's umask, read without changing it where the OS allows."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, but brief)
    os.umask(mask)
    return mask


class AtomicFile:
    """A temporary file beside ``final_path`` that becomes ``final_path`` on :meth:`commit`.

    :meth:`discard` (or never committing) removes it, so an interrupted run never
    leaves a file that looks complete and never clobbers an earlier good one.

    Raises:
        ArtifactError: the output folder cannot be created or written.
    """

    def __init__(self, final_path: Path):
        self.final_path = Path(final_path)
        try:
            self.final_path.parent.mkdir(parents=True, exist_ok=True)
            # The PID in the name lets a later run tell a dead writer's leftovers
            # (nidtools/artifacts/lock.py) from a live one's.
            fd, tmp_name = tempfile.mkstemp(
                prefix=f".{self.final_path.name}.{os.getpid()}.",
                suffix=".tmp",
                dir=self.final_path.parent,
            )
        except OSError as exc:
            raise ArtifactError(
                f"cannot write to {self.final_path.parent}: {exc.strerror or exc}"
            ) from None
        os.close(fd)
        self.tmp_path = Path(tmp_name)

    def commit(self) -> None:
        # mkstemp makes the file 0600; the artifact gets the mode a plain open() would
        # give it (0666 less the umask), so other users and containers can read it.
        os.chmod(self.tmp_path, 0o666 & ~current_umask())
        os.replace(self.tmp_path, self.final_path)

    def discard(self) -> None:
        self.tmp_path.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_output(final_path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``final_path``; rename it into place on success.

    On any exception (or Ctrl-C) the temporary file is removed and ``final_path`` is
    left as it was.

    Raises:
        ArtifactError: writing failed at the OS level (a full disk, a lost mount):
            ``cannot write PATH: No space left on device``.
    """
    atomic = AtomicFile(final_path)
    try:
        yield atomic.tmp_path
        atomic.commit()
    except OSError as exc:
        atomic.discard()
        raise write_error(atomic.final_path, exc) from None
    except BaseException:
        atomic.discard()
        raise


def check_writable(path: Path) -> None:
    """Fail now, before any work, if ``path`` could not be written later.

    Raises:
        ArtifactError: its folder cannot be created or written.
    """
    AtomicFile(Path(path)).discard()


def reference(target: Path, folder: Path) -> str:
    """How an artifact in ``folder`` records the file ``target`` it refers to: a POSIX
    path relative to ``folder``, so that the two can be moved or opened from anywhere
    together (``../frames.h5``, ``frames.h5``)."""
    rel = os.path.relpath(Path(target).absolute(), Path(folder).absolute())
    return Path(rel).as_posix()


def resolve_reference(folder: Path, *stored: str | None) -> Path | None:
    """The first file that exists of ``stored`` paths, each taken relative to ``folder``
    (what :func:`reference` writes), else as written (an absolute path, or one relative
    to the current folder, as older artifacts stored them); None if none exists."""
    for text in stored:
        if not text:
            continue
        for candidate in (Path(folder) / text, Path(text)):
            if candidate.is_file():
                return candidate
    return None


def write_error(path: Path, exc: OSError) -> ArtifactError:
    """``cannot write PATH: REASON`` for an OS-level write failure, in one line.

    HDF5 reports the OS's error inside a text of its own (``Can't write unprocessed chunk
    data (file write failed: time = ..., errno = 28, error message = 'No space left on
    device', ...)``, over two lines): the reason is the OS's for that errno."""
    found = re.search(r"errno = (\d+)", str(exc))
    if exc.errno:
        reason = os.strerror(exc.errno)
    elif found:
        reason = os.strerror(int(found.group(1)))
    else:
        reason = (exc.strerror or str(exc) or type(exc).__name__).splitlines()[0]
    return ArtifactError(f"cannot write {path}: {reason}")


def check_format(
    path: Path, found_name: object, found_version: Any, expected_name: str, supported: int
) -> int:
    """Refuse a foreign artifact or one newer than this nidtools reads; return its version.

    ``found_version`` is whatever the file held (an int, a numpy integer, a string, None,
    ...), hence ``Any``: a value ``int()`` cannot take is refused below, not by the types.
    """
    if found_name != expected_name:
        what = f"format {found_name!r}" if found_name else "no nidtools format tag"
        raise ArtifactError(f"{path} is not a {expected_name} artifact ({what})")
    try:
        version = int(found_version)
    except (TypeError, ValueError):
        raise ArtifactError(f"{path} has no valid format version ({found_version!r})") from None
    if version > supported:
        raise ArtifactError(
            f"{path} is {expected_name} version {version}, newer than this nidtools reads "
            f"(up to {supported}); upgrade nidtools"
        )
    if version < 1:
        raise ArtifactError(f"{path} has an invalid format version {version}")
    return version


def package_versions() -> dict[str, str]:
    """Installed versions of the packages that shape an artifact's content."""
    out = {}
    for name in _TRACKED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def sha256_file(path: Path, chunk_bytes: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(chunk_bytes):
            digest.update(chunk)
    return digest.hexdigest()
