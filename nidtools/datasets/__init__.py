"""Dataset readers, one per folder layout, chosen by ``dataset.layout`` from
:data:`LAYOUTS` (``auto``: the first whose files are present):

* ``tum``: TUM RGB-D and Bonn RGB-D Dynamic (``rgb.txt``, ``depth.txt``);
* ``replica``: Replica in NICE-SLAM's layout (``results/frame*.jpg``);
* ``folder``: a plain folder (``rgb/``, ``depth/``, ``intrinsics.yaml``).

Each yields :class:`RGBDFrame` lazily through an :class:`RGBDSequence`. A new layout is
one module with a :class:`DatasetLayout` (its ``LAYOUT``) plus one entry in
:data:`nidtools.registry.LAYOUTS` (from outside nidtools: an entry point in the
``nidtools.layouts`` group, or :func:`register_layout` from the module itself).
"""

from __future__ import annotations

from pathlib import Path

from nidtools.config import DatasetConfig
from nidtools.datasets.base import DatasetLayout, FrameRecord, RGBDFrame, RGBDSequence
from nidtools.errors import DatasetError
from nidtools.registry import LAYOUTS

__all__ = [
    "LAYOUTS",
    "DatasetLayout",
    "FrameRecord",
    "RGBDFrame",
    "RGBDSequence",
    "detect_layout",
    "layout",
    "open_sequence",
    "preset_for",
    "register_layout",
]


def register_layout(name: str, target: str) -> None:
    """Add a layout (``module:attribute`` of its :class:`DatasetLayout`); tried last."""
    LAYOUTS.register(name, target)


def layout(name: str) -> DatasetLayout:
    """The :class:`DatasetLayout` of a ``dataset.layout`` name."""
    return LAYOUTS.load(name)


def detect_layout(root: Path) -> str:
    """The first layout of :data:`LAYOUTS` whose files ``root`` holds.

    Raises:
        DatasetError: the folder is missing or matches no known layout.
    """
    root = Path(root)
    if not root.exists():
        raise DatasetError(f"dataset folder {root} does not exist")
    if not root.is_dir():
        raise DatasetError(f"{root} is not a folder")
    layouts = [layout(name) for name in LAYOUTS]
    for known in layouts:
        if known.matches(root):
            return known.name
    expected = ", ".join(known.expected for known in layouts[:-1])
    raise DatasetError(
        f"unknown dataset layout in {root}: expected {expected} or {layouts[-1].expected}"
    )


def open_sequence(root: Path, cfg: DatasetConfig | None = None) -> RGBDSequence:
    """Open a dataset folder of any supported layout, applying ``cfg``'s selection."""
    cfg = cfg or DatasetConfig()
    root = Path(root)
    name = detect_layout(root) if cfg.layout == "auto" else cfg.layout
    reader = layout(name)
    if not root.is_dir():
        raise DatasetError(f"dataset folder {root} does not exist")
    try:
        return reader.open(root, cfg)
    except FileNotFoundError as exc:
        raise DatasetError(f"{name} dataset {root}: missing {exc.filename}") from None
    except PermissionError as exc:
        raise DatasetError(f"cannot read {exc.filename}: permission denied") from None


def preset_for(root: Path, layout_name: str) -> str | None:
    """The shipped preset that fits a dataset: ``tum``, ``bonn``, ``replica`` or None."""
    return layout(layout_name).preset(Path(root))
