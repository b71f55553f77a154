"""Dataset readers: TUM RGB-D / Bonn, Replica (NICE-SLAM layout), and a plain folder.

Each yields :class:`RGBDFrame` lazily through an :class:`RGBDSequence`.
"""

from __future__ import annotations

from pathlib import Path

from nidtools.config import DatasetConfig
from nidtools.datasets.base import FrameRecord, RGBDFrame, RGBDSequence
from nidtools.errors import DatasetError

__all__ = ["FrameRecord", "RGBDFrame", "RGBDSequence", "detect_layout", "open_sequence"]


def detect_layout(root: Path) -> str:
    """``tum``, ``replica`` or ``folder`` from the files in ``root``.

    Raises:
        DatasetError: the folder is missing or matches no known layout.
    """
    root = Path(root)
    if not root.exists():
        raise DatasetError(f"dataset folder {root} does not exist")
    if not root.is_dir():
        raise DatasetError(f"{root} is not a folder")
    if (root / "rgb.txt").is_file():
        return "tum"
    if (root / "results").is_dir() and any((root / "results").glob("frame*")):
        return "replica"
    if (
        (root / "intrinsics.yaml").is_file()
        and (root / "rgb").is_dir()
        and (root / "depth").is_dir()
    ):
        return "folder"
    raise DatasetError(
        f"unknown dataset layout in {root}: expected rgb.txt + depth.txt (TUM/Bonn), "
        "results/frame*.jpg (Replica) or rgb/ + depth/ + intrinsics.yaml (folder)"
    )


def open_sequence(root: Path, cfg: DatasetConfig | None = None) -> RGBDSequence:
    """Open a dataset folder of any supported layout, applying ``cfg``'s selection."""
    from nidtools.datasets.folder import open_folder
    from nidtools.datasets.replica import open_replica
    from nidtools.datasets.tum import open_tum

    cfg = cfg or DatasetConfig()
    root = Path(root)
    layout = detect_layout(root) if cfg.layout == "auto" else cfg.layout
    if not root.is_dir():
        raise DatasetError(f"dataset folder {root} does not exist")
    opener = {"tum": open_tum, "replica": open_replica, "folder": open_folder}[layout]
    try:
        return opener(root, cfg)
    except FileNotFoundError as exc:
        raise DatasetError(f"{layout} dataset {root}: missing {exc.filename}") from None
    except PermissionError as exc:
        raise DatasetError(f"cannot read {exc.filename}: permission denied") from None


def preset_for(root: Path, layout: str) -> str | None:
    """The shipped preset that fits a dataset: ``tum``, ``bonn``, ``replica`` or None."""
    from nidtools.datasets.tum import camera_from_name

    if layout == "tum":
        return "bonn" if camera_from_name(Path(root)) == "bonn" else "tum"
    if layout == "replica":
        return "replica"
    return None
