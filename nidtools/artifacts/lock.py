"""One writer per output folder, and no leftovers of dead writers.

Stages that write a folder (``preprocess``, ``slam``, ``synth``, ``demo``) hold
:func:`output_lock` on it while they run: two runs into one folder (two shells, or two
Make/Snakemake jobs pointed at one place) would otherwise interleave their files. The
lock is an advisory ``flock`` on ``FOLDER/.nid.lock``, which the kernel releases when the
holder exits, also after SIGKILL; the file holds the holder's PID, so the refusal can
name it, and a lock file left by a dead process is taken over with a warning.

Taking the lock also removes the temporary files (``.NAME.PID.*.tmp``, see
:class:`~nidtools.artifacts.base.AtomicFile`) that writers killed mid-write left in the
folder: their PID is gone, so nothing will ever commit or remove them.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import re
import time
from collections.abc import Iterator
from pathlib import Path

from nidtools.errors import ArtifactError

log = logging.getLogger(__name__)

LOCK_FILENAME = ".nid.lock"
#: Temporary files of AtomicFile: ``.NAME.PID.RANDOM.tmp`` (PID since format 2 of the
#: name; older ones, ``.NAME.RANDOM.tmp``, are removed once an hour old).
_TMP = re.compile(r"^\..+\.tmp$")
_TMP_PID = re.compile(r"^\..+\.(\d+)\.[^.]+\.tmp$")
_OLD_TMP_AGE_S = 3600.0
_HELD: set[Path] = set()  # folders this process holds


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, someone else's
    return True


def remove_stale_temp_files(folder: Path) -> int:
    """Remove temporary files of writers that are gone; returns how many."""
    removed = 0
    now = time.time()
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return 0
    for path in entries:
        name = path.name
        if not _TMP.match(name) or not path.is_file():
            continue
        m = _TMP_PID.match(name)
        if m is not None:
            stale = not pid_alive(int(m.group(1)))
        else:
            try:
                stale = now - path.stat().st_mtime > _OLD_TMP_AGE_S
            except OSError:
                continue
        if stale:
            with contextlib.suppress(OSError):
                size_mb = path.stat().st_size / 1e6
                path.unlink()
                removed += 1
                log.info("removed %s (%.0f MB), left by a writer that was killed", name, size_mb)
    return removed


def _holder(lock_path: Path) -> tuple[int, str]:
    """(pid, command) written in a lock file; (0, "") when unreadable."""
    try:
        pid_text, _, command = lock_path.read_text().strip().partition(" ")
        return int(pid_text), command
    except (OSError, ValueError):
        return 0, ""


@contextlib.contextmanager
def output_lock(folder: Path, command: str) -> Iterator[Path]:
    """Hold the exclusive lock of an output folder for the block; yields the folder.

    Creates the folder; if the block fails and the folder was created here and is left
    empty, it is removed again, so a failed run leaves no empty folder behind.

    Raises:
        ArtifactError: another live process holds the folder, or it cannot be created.
    """
    folder = Path(folder)
    key = folder.resolve()
    if key in _HELD:  # re-entered by this process (demo runs every stage in one folder)
        yield folder
        return
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArtifactError(f"cannot write to {folder}: {exc.strerror or exc}") from None
    lock_path = folder / LOCK_FILENAME
    fd = _acquire(folder, lock_path)
    try:
        pid, previous = _holder(lock_path)
        if pid and pid != os.getpid():
            log.warning(
                "%s/ was locked by process %d (%s), which is gone; taking it over",
                folder,
                pid,
                previous or "nid",
            )
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {command}\n".encode())
        remove_stale_temp_files(folder)
        ok = False
        _HELD.add(key)
        try:
            yield folder
            ok = True
        finally:
            _HELD.discard(key)
            # Unlink before unlocking: a process that opened this inode meanwhile sees
            # it is no longer the lock file (see _acquire) and tries again.
            with contextlib.suppress(OSError):
                lock_path.unlink()
            if not ok and created:
                with contextlib.suppress(OSError):
                    folder.rmdir()  # only if empty
    finally:
        os.close(fd)


def _in_use(folder: Path, lock_path: Path) -> ArtifactError:
    pid, command = _holder(lock_path)
    who = f"process {pid}" + (f" ({command})" if command else "") if pid else "another process"
    return ArtifactError(
        f"{folder}/ is in use by {who}; wait for it to finish or write elsewhere (-o)"
    )


def check_free(folder: Path) -> None:
    """Refuse at once a folder another live process holds (:func:`output_lock` takes it
    later): a command checks this before its heavy imports, so a refusal comes in well
    under a second rather than after them."""
    lock_path = Path(folder) / LOCK_FILENAME
    try:
        fd = os.open(lock_path, os.O_RDONLY)
    except OSError:
        return  # no lock file (or none readable): nobody holds it, or output_lock says
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _in_use(Path(folder), lock_path) from None
    finally:
        os.close(fd)


def _acquire(folder: Path, lock_path: Path) -> int:
    for _ in range(20):
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise ArtifactError(f"cannot write to {folder}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _in_use(folder, lock_path) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock_path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # the holder unlinked it as we opened it: try the new file
    raise ArtifactError(f"cannot lock {folder}: the lock file keeps changing")
