"""Reading a mesh file (``extract-mesh``'s output, a ground-truth mesh) as one ``Trimesh``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from nidtools.errors import ArtifactError

if TYPE_CHECKING:
    import trimesh


def read_mesh(path: Path, what: str = "mesh") -> trimesh.Trimesh:
    """The file as one ``trimesh.Trimesh`` (a scene's parts concatenated), vertices as
    stored (no merging); ``what`` names it in errors.

    Raises:
        ArtifactError: a missing or unreadable file, or one trimesh reads as something
            other than a mesh.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{what} {path} does not exist")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on bad files
        raise ArtifactError(f"cannot read {what} {path}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh):  # force="mesh" makes one, short of odd files
        raise ArtifactError(f"{what} {path} has no faces (a point cloud?)")
    return mesh
