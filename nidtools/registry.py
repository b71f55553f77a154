"""Named plug-ins: the front-ends, map kinds, dataset layouts and segmenters a config
chooses by name.

One mechanism for all four. Each kind is a :class:`Registry` of ``name ->
"module:attribute"``, imported only when chosen. An entry comes from one of three places,
in this order (auto-detection tries layouts in it):

1. nidtools' own, listed below;
2. installed plug-in packages, through ``importlib.metadata`` entry points in the kind's
   group, so a package adds a front-end, map kind, layout or segmenter without editing
   nidtools. In the plug-in's ``pyproject.toml``::

       [project.entry-points."nidtools.frontends"]
       mine = "my_package.tracker:MyFrontend"

   Every process reads the same installed metadata, so the mapping process knows a
   plug-in map kind as the command that started it does;
3. :meth:`Registry.register` at run time (a module registering itself on import, a
   test's entry); a map kind registered so is known in the mapping process once that
   process imports the module, which unpickling the kind's config does.

Names are checked when the config is read (:class:`Registered` annotations in
:mod:`nidtools.config`), with one error that lists the known entries.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import sys
from collections.abc import Iterator, MutableMapping
from typing import Any

from nidtools.errors import ConfigError


class Registry(MutableMapping[str, str]):
    """``name -> "module:attribute"`` of one kind of plug-in (see the module doc).

    Args:
        noun: what an entry is, for errors (``front-end``).
        config_key: the config key that names an entry (``slam.tracking.frontend``).
        group: the entry-point group plug-in packages add to (``nidtools.frontends``).
        builtins: nidtools' own entries, in order.
        also: names the config key accepts besides the entries (``auto``).
    """

    def __init__(
        self,
        noun: str,
        config_key: str,
        group: str,
        builtins: dict[str, str],
        also: tuple[str, ...] = (),
    ):
        self.noun, self.config_key, self.group, self.also = noun, config_key, group, also
        self._builtins = dict(builtins)
        self._registered: dict[str, str] = {}
        self._plugins: dict[str, str] | None = None
        self._plugins_path: tuple[str, ...] = ()

    # ------------------------------------------------------------ the entries
    def _entries(self) -> dict[str, str]:
        plugins = self.plugins()
        return {
            **self._builtins,
            **{k: v for k, v in plugins.items() if k not in self._builtins},
            **self._registered,
        }

    def plugins(self) -> dict[str, str]:
        """The entries installed packages declare (read again when ``sys.path`` changed)."""
        path = tuple(sys.path)
        if self._plugins is None or path != self._plugins_path:
            found = importlib.metadata.entry_points(group=self.group)
            self._plugins = {ep.name: ep.value for ep in found}
            self._plugins_path = path
        return self._plugins

    def __getitem__(self, name: str) -> str:
        return self._entries()[name]

    def __setitem__(self, name: str, target: str) -> None:
        self.register(name, target)

    def __delitem__(self, name: str) -> None:
        if name in self._registered:
            del self._registered[name]
        elif name in self._builtins:
            del self._builtins[name]
        else:
            raise KeyError(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries())

    def __len__(self) -> int:
        return len(self._entries())

    def __repr__(self) -> str:
        return f"Registry({self.group}: {', '.join(self)})"

    # ------------------------------------------------------------ use
    def register(self, name: str, target: str) -> None:
        """Add (or replace) an entry: ``target`` is ``module:attribute``."""
        if target.count(":") != 1:
            raise ValueError(f"{self.noun} {name!r}: target {target!r} is not module:attribute")
        self._registered[name] = target

    def check(self, name: Any, where: str | None = None) -> None:
        """Raise :class:`ConfigError` naming the known entries unless ``name`` is one."""
        if name in self.also or (isinstance(name, str) and name in self._entries()):
            return
        known = ", ".join([*self.also, *sorted(self._entries())])
        raise ConfigError(
            f"{where or self.config_key}: {name!r} is not a {self.noun}; known: {known}"
        )

    def load(self, name: str) -> Any:
        """The attribute an entry names, imported now."""
        self.check(name)
        module, attr = self[name].split(":")
        return getattr(importlib.import_module(module), attr)


FRONTENDS = Registry(
    "front-end",
    "slam.tracking.frontend",
    "nidtools.frontends",
    {
        "dense": "nidtools.slam.tracking.frontends.dense:DenseFrontend",
        "hybrid": "nidtools.slam.tracking.frontends.hybrid:HybridFrontend",
    },
)
"""``slam.tracking.frontend`` -> ``module:class`` of a
:class:`~nidtools.slam.tracking.frontends.base.Frontend`."""

MAP_KINDS = Registry(
    "map kind",
    "slam.map.kind",
    "nidtools.map_kinds",
    {"grids": "nidtools.slam.mapping.maps.grids:GridMap"},
)
"""``slam.map.kind`` -> ``module:class`` of a :class:`~nidtools.slam.mapping.maps.base.SceneMap`."""

LAYOUTS = Registry(
    "layout",
    "dataset.layout",
    "nidtools.layouts",
    {
        "tum": "nidtools.datasets.tum:LAYOUT",
        "replica": "nidtools.datasets.replica:LAYOUT",
        "folder": "nidtools.datasets.folder:LAYOUT",
    },
    also=("auto",),
)
"""``dataset.layout`` -> ``module:attribute`` of a
:class:`~nidtools.datasets.base.DatasetLayout`, in the order auto-detection tries them."""

SEGMENTERS = Registry(
    "segmenter",
    "preprocess.segmenter",
    "nidtools.segmenters",
    {
        "none": "nidtools.preprocess.segmenter:NONE",
        "masks": "nidtools.preprocess.segmenter:MASKS",
        "yolo": "nidtools.preprocess.yolo:BACKEND",
    },
)
"""``preprocess.segmenter`` -> ``module:attribute`` of a
:class:`~nidtools.preprocess.segmenter.SegmenterBackend` (onnxruntime loads only when
``yolo`` builds its segmenter)."""

REGISTRIES: dict[str, Registry] = {
    "frontends": FRONTENDS,
    "map_kinds": MAP_KINDS,
    "layouts": LAYOUTS,
    "segmenters": SEGMENTERS,
}
