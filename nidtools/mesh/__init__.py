"""Mesh extraction from the learnt map (``nid extract-mesh``)."""

from nidtools.mesh.extract import MeshSummary, extract_mesh

__all__ = ["MeshSummary", "extract_mesh"]
