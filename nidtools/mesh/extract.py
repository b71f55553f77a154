"""``nid extract-mesh``: marching cubes on the learnt occupancy, culled to what was seen.

1. The map's occupancy (:meth:`SceneMap.occupancy
   <nidtools.slam.mapping.maps.base.SceneMap.occupancy>`, whatever the ``slam.map.kind``) is
   decoded on a regular lattice of ``mesh.voxel_m`` over the map's box,
   in chunks of ``mesh.chunk`` points (memory stays bounded), and the ``mesh.level``
   iso-surface is extracted with scikit-image's marching cubes.
2. Vertex colours are the map's colours there.
3. Culling removes geometry no camera observed, the floating surfaces that inflate
   accuracy numbers: ``frustum`` keeps faces whose vertices lie in the view of some
   tracked camera (within ``max_depth_m``); ``visible`` (default) also requires that
   a frame saw them, not a surface in front of them (their depth at most the
   measured depth + ``visibility_margin_m``; every tracked frame's depth is kept in
   the checkpoint at 1/8 resolution for this).
4. Vertices move into the output frame (the ground truth's, as ``traj.txt``) and the
   mesh is written with trimesh: PLY, OBJ or GLB by the file's extension.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import torch
import trimesh
from skimage.measure import marching_cubes

from nidtools.artifacts.base import atomic_output, check_writable
from nidtools.camera import PinholeCamera
from nidtools.config import MeshConfig
from nidtools.errors import ArtifactError
from nidtools.progress import Progress
from nidtools.slam.mapping.maps import SceneMap
from nidtools.slam.run.checkpoint import SlamCheckpoint
from nidtools.threads import limit_threads, resolve_threads

MESH_SUFFIXES = (".ply", ".obj", ".glb")


@dataclass
class MeshSummary:
    output: Path
    vertices: int
    faces: int
    faces_before_culling: int
    seconds: float

    def lines(self) -> list[str]:
        kept = 100 * self.faces / max(self.faces_before_culling, 1)
        return [
            f"wrote {self.output}: {self.vertices} vertices, {self.faces} faces "
            f"({kept:.0f}% kept by culling) in {self.seconds:.1f} s"
        ]


def _lattice_axes(nmap: SceneMap, voxel_m: float) -> list[np.ndarray]:
    """The x, y and z coordinates of the marching-cubes lattice over the map, metres."""
    lo, hi = nmap.bounds
    return [np.arange(lo[k], hi[k] + 1e-9, voxel_m) for k in range(3)]


def occupancy_volume(
    nmap: SceneMap, voxel_m: float, chunk: int, on_slab=None
) -> tuple[np.ndarray, np.ndarray]:
    """(nx, ny, nz) float32 occupancy on the lattice ``lo + voxel_m * (i, j, k)``, and ``lo``.

    ``on_slab(done, total)``, if given, is called after each chunk of x slices.
    """
    lo = nmap.bounds[0]
    axes = _lattice_axes(nmap, voxel_m)
    shape = tuple(len(a) for a in axes)
    vol = np.empty(shape, dtype=np.float32)
    yz = np.stack(np.meshgrid(axes[1], axes[2], indexing="ij"), -1).reshape(-1, 2)
    per_slab = max(1, chunk // len(yz))
    with torch.no_grad():
        for i0 in range(0, shape[0], per_slab):
            xs = axes[0][i0 : i0 + per_slab]
            pts = np.concatenate(
                [np.repeat(xs, len(yz))[:, None], np.tile(yz, (len(xs), 1))], axis=1
            )
            occ = nmap.occupancy(torch.from_numpy(pts.astype(np.float32)))
            vol[i0 : i0 + len(xs)] = occ.numpy().reshape(len(xs), shape[1], shape[2])
            if on_slab is not None:
                on_slab(min(i0 + per_slab, shape[0]), shape[0])
    return vol, lo


def vertex_colors(nmap: SceneMap, verts: np.ndarray, chunk: int) -> np.ndarray:
    """(V, 4) uint8 RGBA: the map's colour at each vertex (world, map frame)."""
    out = np.zeros((len(verts), 4), dtype=np.uint8)
    out[:, 3] = 255
    with torch.no_grad():
        for s in range(0, len(verts), chunk):
            p = torch.from_numpy(verts[s : s + chunk].astype(np.float32))
            inside = nmap.contains(p)
            rgb = torch.zeros(len(p), 3)
            if inside.any():
                _, col = nmap.query(p[inside])
                assert col is not None  # queried with colour
                rgb[inside] = col
            out[s : s + chunk, :3] = (rgb.numpy() * 255 + 0.5).clip(0, 255).astype(np.uint8)
    return out


def seen_vertices(
    verts: np.ndarray,
    poses: dict[int, np.ndarray],
    camera: PinholeCamera,
    cfg: MeshConfig,
    view_depths: dict[int, np.ndarray] | None,
    stride: int,
) -> np.ndarray:
    """(V,) bool: vertices (world, map frame) some tracked camera saw (see module doc)."""
    keep = np.zeros(len(verts), dtype=bool)
    for i, T in poses.items():
        if view_depths is not None and i not in view_depths:
            continue  # a lost frame: never mapped, so it vouches for nothing
        keep |= camera.sees(
            verts,
            T,
            None if view_depths is None else view_depths[i],
            depth_stride=stride,
            margin_m=cfg.visibility_margin_m,
            far_m=cfg.max_depth_m,
        )
    return keep


def extract_mesh(
    ckpt_path: Path, out_path: Path, cfg: MeshConfig, progress: bool = False
) -> MeshSummary:
    """Extract, colour, cull and write the mesh of a slam checkpoint.

    ``progress``: a bar (or, off a terminal, a line now and then) over the occupancy
    queries, the bulk of the time, then marching cubes, culling, colour and writing.

    Raises:
        ArtifactError: unreadable checkpoint, an unknown output extension, a map with
            no surface, or an output that cannot be written.
    """
    t0 = time.perf_counter()
    out_path = Path(out_path)
    if out_path.suffix.lower() not in MESH_SUFFIXES:
        raise ArtifactError(
            f"{out_path}: the mesh format comes from the extension, "
            f"one of {', '.join(MESH_SUFFIXES)}"
        )
    check_writable(out_path)  # before the minutes of work, not after
    limit_threads(resolve_threads(cfg.threads))
    ckpt = SlamCheckpoint(ckpt_path)
    nmap = ckpt.scene_map()
    camera = ckpt.camera
    n_slices = len(_lattice_axes(nmap, cfg.voxel_m)[0])
    with Progress(n_slices + 4, "extract-mesh", "step", enabled=progress) as bar:

        def step(name: str) -> None:
            """One of the four steps after the occupancy queries is done; ``name`` next."""
            bar.update()
            bar.set_postfix_str(name)

        bar.set_postfix_str("occupancy")
        vol, lo = occupancy_volume(
            nmap, cfg.voxel_m, cfg.chunk, on_slab=lambda done, _: bar.update(done - bar.n)
        )
        if not (vol.min() < cfg.level < vol.max()):
            raise ArtifactError(f"the map in {ckpt_path} has no surface at occupancy {cfg.level}")
        bar.set_postfix_str("marching cubes")
        verts, faces, _, _ = marching_cubes(vol, cfg.level, spacing=(cfg.voxel_m,) * 3)
        verts = verts.astype(np.float64) + lo
        n_faces = len(faces)
        step("culling")
        if cfg.cull != "none":
            faces = faces[_seen(verts, ckpt, camera, cfg)[faces].all(axis=1)]
        step("colour")
        mesh = trimesh.Trimesh(verts, faces, process=False)
        mesh.remove_unreferenced_vertices()
        # A mesh made from vertices and faces has colour visuals (trimesh types it wider).
        colors = vertex_colors(nmap, np.asarray(mesh.vertices), cfg.chunk)
        cast(trimesh.visual.ColorVisuals, mesh.visual).vertex_colors = colors
        step("writing")
        mesh.apply_transform(ckpt.T_out_world)
        with atomic_output(out_path) as tmp:  # a failed write: ArtifactError, nothing left
            mesh.export(tmp, file_type=out_path.suffix.lower()[1:])
        bar.update()
    return MeshSummary(
        out_path, len(mesh.vertices), len(mesh.faces), n_faces, time.perf_counter() - t0
    )


def _seen(
    verts: np.ndarray, ckpt: SlamCheckpoint, camera: PinholeCamera, cfg: MeshConfig
) -> np.ndarray:
    """:func:`seen_vertices` with the tracked poses (and view depths) of a checkpoint."""
    depths, stride = ckpt.view_depths()
    return seen_vertices(
        verts, ckpt.poses(), camera, cfg, depths if cfg.cull == "visible" else None, stride
    )
