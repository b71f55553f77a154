"""Progress that a person sees: a bar on a terminal, a line every N seconds in a log.

Batch jobs (Make, Snakemake, SLURM) write stderr to a file, where a redrawn bar is
noise and no bar is silence for hours. :class:`Progress` draws tqdm's bar when stderr
is a terminal and otherwise prints one plain line every ``NID_PROGRESS_SECONDS``
seconds (default 10: the demo's 101 s of slam printed one line at 30 s; 0 prints every
step), e.g.::

    slam: 120/200 frames (60%), 0.25 s/frame, about 20 s left; building the map 10/30

``--quiet`` (``enabled=False``) silences both.
"""

from __future__ import annotations

import os
import sys
import time
from typing import IO

from tqdm import tqdm

DEFAULT_INTERVAL_S = 10.0


def _interval_s() -> float:
    try:
        return max(float(os.environ.get("NID_PROGRESS_SECONDS", DEFAULT_INTERVAL_S)), 0.0)
    except ValueError:
        return DEFAULT_INTERVAL_S


class Progress:
    """``total`` steps of ``desc``; the subset of tqdm's API the stages use."""

    def __init__(
        self,
        total: int,
        desc: str,
        unit: str = "frame",
        enabled: bool = True,
        stream: IO[str] | None = None,
        interval_s: float | None = None,
    ):
        self.total, self.desc, self.unit = int(total), desc, unit
        self.n = 0
        self._postfix = ""
        self._stream = stream if stream is not None else sys.stderr
        self._t0 = time.perf_counter()
        self._interval = _interval_s() if interval_s is None else interval_s
        self._last_line = self._t0
        self._bar = None
        self._lines = False
        if enabled:
            is_tty = getattr(self._stream, "isatty", lambda: False)()
            if is_tty:
                self._bar = tqdm(
                    total=self.total, desc=desc, unit=unit, leave=False, file=self._stream
                )
            else:
                self._lines = True

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self._t0

    def update(self, n: int = 1) -> None:
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        elif self._lines:
            now = time.perf_counter()
            if now - self._last_line >= self._interval:
                self._last_line = now
                self._write_line()

    def set_postfix_str(self, text: str) -> None:
        """A short note after the counts (what the stage is doing now)."""
        self._postfix = text
        if self._bar is not None:
            self._bar.set_postfix_str(text)
        elif self._lines and time.perf_counter() - self._last_line >= self._interval:
            self._last_line = time.perf_counter()
            self._write_line()

    def _write_line(self) -> None:
        elapsed = self.elapsed_s
        share = f" ({100 * self.n / self.total:.0f}%)" if self.total else ""
        rate = ""
        if self.n:
            per = elapsed / self.n
            left = per * max(self.total - self.n, 0)
            rate = f", {per:.2f} s/{self.unit}, about {left:.0f} s left"
        note = f"; {self._postfix}" if self._postfix else ""
        self._stream.write(f"{self.desc}: {self.n}/{self.total} {self.unit}s{share}{rate}{note}\n")
        self._stream.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self._lines = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
