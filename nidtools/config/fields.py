"""What a config value may be: ranges (:class:`In`), registry names (:class:`Registered`),
and the short forms the sections use."""

from __future__ import annotations

import reprlib
from dataclasses import dataclass
from typing import Annotated, Any

from nidtools.errors import ConfigError

MAX_SHOWN_CHARS = 200
"""Error messages show at most this much of a value."""


@dataclass(frozen=True)
class In:
    """The range a config value must lie in, in interval notation, e.g. ``In("(0, 2]")``
    (``inf`` for no bound); checked where the value is read (:func:`from_dict`)."""

    interval: str

    def _bounds(self) -> tuple[float, float, bool, bool]:
        lo_s, hi_s = self.interval[1:-1].split(",")
        return float(lo_s), float(hi_s), self.interval[0] == "(", self.interval[-1] == ")"

    def check(self, value: Any, where: str) -> None:
        lo, hi, lo_open, hi_open = self._bounds()
        below = value < lo or (lo_open and value == lo)
        above = value > hi or (hi_open and value == hi)
        if below or above or value != value:  # NaN is in no range
            raise ConfigError(
                f"{where} = {shown_value(value)} is out of range: it must be in {self}"
            )

    def __str__(self) -> str:
        return self.interval


@dataclass(frozen=True)
class Registered:
    """The value must name an entry of a registry of :mod:`nidtools.registry`
    (``frontends``, ``map_kinds``, ``layouts``, ``segmenters``): nidtools' own, an
    installed plug-in's, or one registered at run time; checked where the value is read."""

    registry: str

    def check(self, value: Any, where: str) -> None:
        from nidtools.registry import REGISTRIES

        REGISTRIES[self.registry].check(value, where)

    def __str__(self) -> str:
        return f"a name of {self.registry}"


Positive = Annotated[float, In("(0, inf)")]
NonNegative = Annotated[float, In("[0, inf)")]
Share = Annotated[float, In("[0, 1]")]
Count = Annotated[int, In("[0, inf)")]
AtLeastOne = Annotated[int, In("[1, inf)")]


def shown_value(value: Any) -> str:
    """``repr(value)``, cut to :data:`MAX_SHOWN_CHARS` (a value may be huge: a YAML
    list of a million items)."""
    shorten = reprlib.Repr()
    shorten.maxstring = shorten.maxother = MAX_SHOWN_CHARS
    text = shorten.repr(value)
    return text if len(text) <= MAX_SHOWN_CHARS else text[: MAX_SHOWN_CHARS - 3] + "..."
