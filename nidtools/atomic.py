"""Atomic writes: a file appears under its name complete, or not at all.

Every artifact and text output of nidtools is written to a temporary name beside its
final path and renamed into place when complete (:func:`atomic_output`), so an
interrupted run never leaves a file that looks complete and never clobbers an earlier
good one. This sits at the bottom of the house: the artifact formats
(:mod:`nidtools.artifacts`) and the trajectory files (:mod:`nidtools.trajectory`) both
write through it.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

from nidtools.errors import ArtifactError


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
