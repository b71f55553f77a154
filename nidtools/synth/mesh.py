"""The ground-truth mesh of the static scene, built from the same boxes the renderer uses.

Each box face is cut into a grid of cells of about ``cell_m`` (two triangles each),
so the mesh samples evenly and its cells can be marked as seen: ``mesh_seen.ply``
keeps only the cells some actor-free ray hit within the sensor's range — what a
perfect reconstruction of this camera path could contain.
"""

from __future__ import annotations

import numpy as np
import trimesh

from nidtools.synth.primitives import Box
from nidtools.synth.scene import Scene
from nidtools.synth.textures import sample


def _face_cells(box: Box, face: int, cell_m: float) -> tuple[int, int, float, float]:
    axis = face // 2
    a1, a2 = (axis + 1) % 3, (axis + 2) % 3
    nu = max(1, int(np.ceil(2 * box.half[a1] / cell_m)))
    nv = max(1, int(np.ceil(2 * box.half[a2] / cell_m)))
    return nu, nv, 2 * box.half[a1] / nu, 2 * box.half[a2] / nv


class SeenCells:
    """Which cells of which box faces were hit by a ray, accumulated over views.

    All faces' cells live in one flat boolean array; per (box, face) key the tables
    below give its offset and grid, so marking a view is a single vectorised pass.
    """

    def __init__(self, scene: Scene, cell_m: float):
        n_keys = 6 * len(scene.boxes)
        self._nu = np.zeros(n_keys, np.int64)
        self._nv = np.zeros(n_keys, np.int64)
        self._du = np.ones(n_keys)
        self._dv = np.ones(n_keys)
        for k, box in enumerate(scene.boxes):
            for f in range(6):
                key = 6 * k + f
                self._nu[key], self._nv[key], self._du[key], self._dv[key] = _face_cells(
                    box, f, cell_m
                )
        sizes = self._nu * self._nv
        self._offset = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        self._flat = np.zeros(int(sizes.sum()), dtype=bool)

    def add(
        self, box_id: np.ndarray, face: np.ndarray, uv_m: np.ndarray, valid: np.ndarray
    ) -> None:
        """Mark the cells hit by the valid pixels of one view.

        Args:
            box_id, face: (H, W) ints from the render; uv_m: (H, W, 2); valid: (H, W) bool.
        """
        sel = valid & (box_id >= 0) & (face >= 0)
        key = box_id[sel] * 6 + face[sel]
        uv = uv_m[sel]
        iu = np.clip((uv[:, 0] / self._du[key]).astype(np.int64), 0, self._nu[key] - 1)
        iv = np.clip((uv[:, 1] / self._dv[key]).astype(np.int64), 0, self._nv[key] - 1)
        self._flat[self._offset[key] + iu * self._nv[key] + iv] = True

    def grid(self, box_index: int, face: int) -> np.ndarray:
        """(nu, nv) bool: the seen cells of one face."""
        key = 6 * box_index + face
        o, nu, nv = self._offset[key], self._nu[key], self._nv[key]
        return self._flat[o : o + nu * nv].reshape(nu, nv)

    def share_seen(self) -> float:
        return float(self._flat.mean()) if self._flat.size else 0.0


def scene_mesh(scene: Scene, cell_m: float, seen: SeenCells | None = None) -> trimesh.Trimesh:
    """The static scene as one triangle mesh (normals facing into the room's free space).

    With ``seen``, only the cells marked there are kept. Vertex colours are the
    surfaces' albedo.
    """
    vertices, faces, colors = [], [], []
    n_vert = 0
    for k, box in enumerate(scene.boxes):
        for f in range(6):
            corners, (nu, nv) = box.face_grid(f, cell_m)
            keep = np.ones((nu, nv), bool) if seen is None else seen.grid(k, f)
            if not keep.any():
                continue
            iu, iv = np.nonzero(keep)
            stride = nv + 1  # grid vertex (a, b) is corners[a, b], flat index a * stride + b
            p00, p10 = iu * stride + iv, (iu + 1) * stride + iv
            p11, p01 = (iu + 1) * stride + iv + 1, iu * stride + iv + 1
            tri = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
            outward_plus = f % 2 == 1  # face on the +axis side has outward normal +axis
            if outward_plus == box.inside:  # (p00, p10, p11) winds towards +axis
                tri = tri[:, ::-1]
            flat = corners.reshape(-1, 3)
            used, inverse = np.unique(tri, return_inverse=True)
            vertices.append(flat[used])
            faces.append(inverse.reshape(tri.shape) + n_vert)
            n_vert += len(used)
            # Albedo at the vertices, in the face's own uv (metres from its min corner).
            axis = f // 2
            a1, a2 = (axis + 1) % 3, (axis + 2) % 3
            gu, gv = np.divmod(used, nv + 1)
            uv = np.stack([gu * 2 * box.half[a1] / nu, gv * 2 * box.half[a2] / nv], 1)
            tex_id = scene.room_face_textures[f] if box.inside else box.texture
            offset = 0.0 if box.inside else 0.37 * f
            colors.append(sample(scene.textures[tex_id], uv + offset))
    mesh = trimesh.Trimesh(
        np.concatenate(vertices),
        np.concatenate(faces),
        process=False,
        vertex_colors=(np.concatenate(colors) * 255).clip(0, 255).astype(np.uint8),
    )
    return mesh
