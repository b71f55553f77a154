"""Mesh files read as one Trimesh, with one-line errors for what cannot be read."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nidtools.artifacts.mesh_file import read_mesh
from nidtools.errors import ArtifactError


def test_a_mesh_is_read_with_its_vertices_as_stored(tmp_path):
    box = trimesh.creation.box()
    # Duplicated vertices: a reader that merged them would lose the count.
    verts = box.vertices[box.faces].reshape(-1, 3)
    faces = np.arange(len(verts)).reshape(-1, 3)
    trimesh.Trimesh(verts, faces, process=False).export(tmp_path / "m.ply")
    mesh = read_mesh(tmp_path / "m.ply")
    assert len(mesh.vertices) == len(verts) and len(mesh.faces) == len(faces)


def test_missing_and_unreadable_files_are_artifact_errors(tmp_path):
    with pytest.raises(ArtifactError, match=r"ground-truth mesh .* does not exist"):
        read_mesh(tmp_path / "none.ply", "ground-truth mesh")
    (tmp_path / "junk.ply").write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(ArtifactError, match="cannot read mesh"):
        read_mesh(tmp_path / "junk.ply")
