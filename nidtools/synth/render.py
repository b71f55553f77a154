"""Vectorised ray casting of a :class:`~nidtools.synth.scene.Scene` from a pinhole camera.

One ray per pixel through its centre; each shape is intersected with all rays at
once and the nearest hit wins. Shading is Lambertian under two fixed directional
lights plus ambient, so a surface looks the same from every view (what
photometric tracking assumes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.synth.primitives import Hit
from nidtools.synth.scene import Scene
from nidtools.synth.textures import sample

_LIGHTS = np.array([[0.35, -0.45, 0.82], [-0.6, 0.5, 0.62]])
_LIGHTS /= np.linalg.norm(_LIGHTS, axis=1, keepdims=True)
_LIGHT_WEIGHTS = np.array([0.45, 0.2])
_AMBIENT = 0.42


@dataclass
class Render:
    """One rendered view.

    Attributes:
        color: (H, W, 3) float32 RGB in [0, 1].
        depth_m: (H, W) float32 z-depth (along the optical axis), exact; inf where no hit.
        cos_incidence: (H, W) float32 |normal . ray|, for the sensor model.
        dynamic_mask: (H, W) bool, pixels where an actor is the nearest surface.
        people_mask: (H, W) bool, the part of ``dynamic_mask`` that is people (not
            pushed objects): what a person-only segmenter could find.
        static_box: (H, W) int index of the static box hit by the actor-free ray (-1 none).
        static_face: (H, W) int face of that box; static_uv: (H, W, 2) its surface coords.
        static_depth_m, static_color: the same view without actors.
    """

    color: np.ndarray
    depth_m: np.ndarray
    cos_incidence: np.ndarray
    dynamic_mask: np.ndarray
    people_mask: np.ndarray
    static_color: np.ndarray
    static_depth_m: np.ndarray
    static_box: np.ndarray
    static_face: np.ndarray
    static_uv: np.ndarray


class Renderer:
    """Renders ``scene`` through ``camera``; the per-pixel camera rays are computed once."""

    def __init__(self, scene: Scene, camera: PinholeCamera):
        self.scene = scene
        self.camera = camera
        u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
        rays = np.stack(
            [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(u.shape)], -1
        ).reshape(-1, 3)
        norm = np.linalg.norm(rays, axis=1)
        self._dirs_cam = rays / norm[:, None]  # unit directions, camera frame
        self._z_per_t = 1.0 / norm  # z-depth per metre along the unit ray

    def _rays_in_view(self, shape, T_world_cam: np.ndarray) -> np.ndarray | None:
        """Indices of the pixels whose rays can hit ``shape`` (its projected bounding
        box, padded by a pixel), or None when it straddles the image plane (test all)."""
        corners = shape.corners()
        R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
        p = (corners - t) @ R  # camera frame
        if np.any(p[:, 2] <= 0.05):
            return None
        cam = self.camera
        u = cam.fx * p[:, 0] / p[:, 2] + cam.cx
        v = cam.fy * p[:, 1] / p[:, 2] + cam.cy
        u0, u1 = int(max(np.floor(u.min()) - 1, 0)), int(min(np.ceil(u.max()) + 1, cam.width - 1))
        v0, v1 = int(max(np.floor(v.min()) - 1, 0)), int(min(np.ceil(v.max()) + 1, cam.height - 1))
        if u0 > u1 or v0 > v1:
            return np.zeros(0, np.int64)
        rows = np.arange(v0, v1 + 1)[:, None] * cam.width
        return (rows + np.arange(u0, u1 + 1)[None, :]).ravel()

    def _shade(self, albedo: np.ndarray, normal: np.ndarray) -> np.ndarray:
        diffuse = np.clip(normal @ _LIGHTS.T, 0, None) @ _LIGHT_WEIGHTS
        return albedo * (_AMBIENT + diffuse)[:, None]

    def _static(self, o: np.ndarray, d: np.ndarray, T_world_cam: np.ndarray):
        n = len(d)
        room = self.scene.boxes[0]  # rays start inside it, so every ray hits it
        hit = room.intersect(o, d)
        t, normal, uv, face = hit.t.copy(), hit.normal.copy(), hit.uv_m.copy(), hit.face.copy()
        box_id = np.zeros(n, np.int64)
        for k, box in enumerate(self.scene.boxes[1:], start=1):
            idx = self._rays_in_view(box, T_world_cam)
            if idx is None:
                idx = np.arange(n)
            if idx.size == 0:
                continue
            hit = box.intersect(o, d[idx])
            closer = hit.t < t[idx]
            sel = idx[closer]
            t[sel] = hit.t[closer]
            normal[sel] = hit.normal[closer]
            uv[sel] = hit.uv_m[closer]
            face[sel] = hit.face[closer]
            box_id[sel] = k
        color = np.zeros((n, 3), np.float32)
        order = np.argsort(box_id * 6 + np.maximum(face, 0), kind="stable")
        key = (box_id * 6 + np.maximum(face, 0))[order]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        for s0, s1 in zip(starts, np.r_[starts[1:], n], strict=True):
            k, f = divmod(int(key[s0]), 6)
            pix = order[s0:s1]
            box = self.scene.boxes[k]
            if box.inside:
                tex = self.scene.textures[self.scene.room_face_textures[f]]
                color[pix] = sample(tex, uv[pix])
            else:
                # Offset the texture per face so that faces of one box differ.
                color[pix] = sample(self.scene.textures[box.texture], uv[pix] + 0.37 * f)
        return t, normal, uv, face, box_id, self._shade(color, normal)

    def _actors(self, o: np.ndarray, d: np.ndarray, t_s: float, T_world_cam: np.ndarray):
        n = len(d)
        t = np.full(n, np.inf)
        color = np.zeros((n, 3))
        normal = np.zeros((n, 3))
        person = np.zeros(n, dtype=bool)
        for actor in self.scene.actors:
            for shape in actor.shapes(t_s):
                idx = self._rays_in_view(shape, T_world_cam)
                if idx is None:
                    idx = np.arange(n)
                if idx.size == 0:
                    continue
                hit: Hit = shape.intersect(o, d[idx])
                closer = hit.t < t[idx]
                if not closer.any():
                    continue
                sel = idx[closer]
                t[sel] = hit.t[closer]
                normal[sel] = hit.normal[closer]
                color[sel] = sample(self.scene.textures[shape.texture], hit.uv_m[closer])
                person[sel] = actor.kind == "person"
        return t, normal, self._shade(color, normal), person

    def render(self, T_world_cam: np.ndarray, t_s: float) -> Render:
        """Render the view of camera pose ``T_world_cam`` (4, 4) at time ``t_s``."""
        H, W = self.camera.height, self.camera.width
        R, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
        d = self._dirs_cam @ R.T
        t_st, n_st, uv, face, box_id, c_st = self._static(o, d, T_world_cam)
        t_ac, n_ac, c_ac, person = self._actors(o, d, t_s, T_world_cam)
        dyn = t_ac < t_st
        t = np.where(dyn, t_ac, t_st)
        normal = np.where(dyn[:, None], n_ac, n_st)
        color = np.where(dyn[:, None], c_ac, c_st)
        cos_dyn = np.abs(np.einsum("ij,ij->i", normal, d))
        return Render(
            color=color.reshape(H, W, 3).astype(np.float32),
            depth_m=(t * self._z_per_t).reshape(H, W).astype(np.float32),
            cos_incidence=cos_dyn.reshape(H, W).astype(np.float32),
            dynamic_mask=dyn.reshape(H, W),
            people_mask=(dyn & person).reshape(H, W),
            static_color=c_st.reshape(H, W, 3).astype(np.float32),
            static_depth_m=(t_st * self._z_per_t).reshape(H, W).astype(np.float32),
            static_box=box_id.reshape(H, W),
            static_face=face.reshape(H, W),
            static_uv=uv.reshape(H, W, 2),
        )
