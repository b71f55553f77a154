"""Input paths that are not files: a FIFO, a socket or a device given where a file is
read would block the reader forever (``nid evaluate FIFO`` hung until killed), so every
reader refuses them at once, by what they are.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)


def special_kind(path: str | os.PathLike) -> str | None:
    """What ``path`` is when it is neither a regular file nor a folder (``"a FIFO (named
    pipe)"``, ...); None for a file, a folder or a path that does not exist."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    return next((kind for test, kind in _KINDS if test(mode)), None)


def refuse_special(path: str | os.PathLike, what: str, error: type[Exception]) -> None:
    """Raise ``error`` (one line naming ``what`` and ``path``) if ``path`` is a FIFO,
    socket or device."""
    kind = special_kind(path)
    if kind is not None:
        raise error(f"{what} {Path(path)} is {kind}, not a regular file")
