"""Meshes with known geometry for the reconstruction and rendering tests, built with trimesh."""

from __future__ import annotations

import numpy as np
import trimesh

from nidtools.camera import PinholeCamera

#: A small camera: the image spans x/z in [-0.5, 0.5) and y/z in [-0.4, 0.4).
CAMERA = PinholeCamera(width=100, height=80, fx=100.0, fy=100.0, cx=49.5, cy=39.5)


def plane(size_x: float = 1.0, size_y: float = 1.0, z: float = 0.0, edge: float = 0.02):
    """A horizontal rectangle centred on the z axis at height ``z``, subdivided."""
    hx, hy = size_x / 2, size_y / 2
    v = np.array([[-hx, -hy, z], [hx, -hy, z], [hx, hy, z], [-hx, hy, z]])
    mesh = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    return mesh.subdivide_to_size(edge)


def sphere(radius: float, subdivisions: int = 6):
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)


def upper_half(mesh):
    """The faces of ``mesh`` whose centroid lies above z = 0."""
    keep = mesh.vertices[mesh.faces].mean(axis=1)[:, 2] > 0
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


def looking_down(height: float) -> np.ndarray:
    """(4, 4) camera-to-world pose at (0, 0, height), optical axis along -z (world)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # x right, y down (-y world), z forward (-z)
    T[2, 3] = height
    return T
