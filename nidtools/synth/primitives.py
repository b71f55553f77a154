"""Analytic shapes that rays are cast against, all rays sharing one origin (the camera).

Every ``intersect`` takes the ray origin ``o`` (3,) and unit directions ``d`` (N, 3)
in world coordinates and returns a :class:`Hit`: the ray parameter ``t`` (metres
along the unit direction, ``inf`` where missed), the world normal facing the ray,
and surface coordinates ``uv_m`` (metres) for texturing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_EPS = 1e-6


@dataclass
class Hit:
    t: np.ndarray  # (N,) metres, inf where missed
    normal: np.ndarray  # (N, 3) world, unit, facing the ray origin
    uv_m: np.ndarray  # (N, 2) surface coordinates, metres
    face: np.ndarray  # (N,) int face index (boxes: 2 * axis + side), -1 where missed


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Box:
    """A box rotated by ``yaw`` about the world z axis.

    ``inside=True`` makes it a room: rays from inside hit its walls from within,
    and its normals point inwards.
    """

    center: np.ndarray
    half: np.ndarray
    yaw: float = 0.0
    texture: int = 0
    inside: bool = False
    name: str = "box"
    R: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64)
        self.half = np.asarray(self.half, dtype=np.float64)
        self.R = _rot_z(self.yaw)

    def corners(self) -> np.ndarray:
        """(8, 3) world corners, for culling rays to the box's image rectangle."""
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        return (signs * self.half) @ self.R.T + self.center

    def intersect(self, o: np.ndarray, d: np.ndarray) -> Hit:
        # Slab test, one axis at a time on 1-D arrays (cheaper than (N, 3) temporaries).
        o_l = self.R.T @ (o - self.center)
        d_l = d @ self.R  # rows: R^T d
        n = len(d)
        if self.inside:
            return self._intersect_inside(o_l, d_l)
        t_near = np.full(n, -np.inf)
        t_far = np.full(n, np.inf)
        ax_near = np.zeros(n, np.int64)
        for a in range(3):
            da = d_l[:, a]
            inv = 1.0 / np.where(np.abs(da) < 1e-12, 1e-12, da)
            t1 = (-self.half[a] - o_l[a]) * inv
            t2 = (self.half[a] - o_l[a]) * inv
            lo = np.minimum(t1, t2)
            upd = lo > t_near
            t_near[upd] = lo[upd]
            ax_near[upd] = a
            np.minimum(t_far, np.maximum(t1, t2), out=t_far)
        ok = (t_near <= t_far) & (t_near > _EPS)
        return self._hit(o_l, d_l, np.where(ok, t_near, np.inf), ax_near, ok)

    def _intersect_inside(self, o_l: np.ndarray, d_l: np.ndarray) -> Hit:
        """From inside the box every ray leaves through the wall it points at."""
        n = len(d_l)
        t_far = np.full(n, np.inf)
        ax_far = np.zeros(n, np.int64)
        for a in range(3):
            da = d_l[:, a]
            bound = np.where(da > 0, self.half[a], -self.half[a])
            ta = (bound - o_l[a]) / np.where(np.abs(da) < 1e-12, 1e-12, da)
            upd = ta < t_far
            t_far[upd] = ta[upd]
            ax_far[upd] = a
        ok = np.all(np.abs(o_l) < self.half) & (t_far > _EPS)
        return self._hit(o_l, d_l, np.where(ok, t_far, np.inf), ax_far, ok)

    def _hit(
        self, o_l: np.ndarray, d_l: np.ndarray, t: np.ndarray, axis: np.ndarray, ok: np.ndarray
    ) -> Hit:
        # Per-axis selections as one-hot masks: no gathers of (N, 3) rows.
        onehot = axis[:, None] == np.arange(3)
        p_l = o_l + d_l * np.where(ok, t, 0.0)[:, None]
        n_l = -np.sign(d_l) * onehot
        side = (np.where(onehot, p_l, 0.0).sum(axis=1) > 0).astype(np.int64)
        shifted = p_l + self.half  # metres from the box's min corner
        u = np.where(axis == 0, shifted[:, 1], np.where(axis == 1, shifted[:, 2], shifted[:, 0]))
        v = np.where(axis == 0, shifted[:, 2], np.where(axis == 1, shifted[:, 0], shifted[:, 1]))
        normal = n_l if self.yaw == 0 else n_l @ self.R.T
        face = np.where(ok, 2 * axis + side, -1)
        return Hit(t, normal, np.stack([u, v], axis=1), face)

    def face_grid(self, face: int, cell_m: float) -> tuple[np.ndarray, tuple[int, int]]:
        """World corners of the cell grid of one face: ((nu+1, nv+1, 3), (nu, nv)).

        Face ``2 * axis + side`` spans the other two local axes in order
        ``(axis + 1) % 3``, ``(axis + 2) % 3``, as :meth:`intersect`'s ``uv_m`` does.
        """
        axis, side = divmod(face, 2)
        a1, a2 = (axis + 1) % 3, (axis + 2) % 3
        nu = max(1, int(np.ceil(2 * self.half[a1] / cell_m)))
        nv = max(1, int(np.ceil(2 * self.half[a2] / cell_m)))
        u = np.linspace(-self.half[a1], self.half[a1], nu + 1)
        v = np.linspace(-self.half[a2], self.half[a2], nv + 1)
        uu, vv = np.meshgrid(u, v, indexing="ij")
        p = np.zeros((nu + 1, nv + 1, 3))
        p[..., axis] = self.half[axis] * (1 if side else -1)
        p[..., a1] = uu
        p[..., a2] = vv
        return p @ self.R.T + self.center, (nu, nv)


@dataclass
class Capsule:
    """A capsule along the segment a-b with radius r (a person's body)."""

    a: np.ndarray
    b: np.ndarray
    r: float
    texture: int = 0

    def corners(self) -> np.ndarray:
        lo = np.minimum(self.a, self.b) - self.r
        hi = np.maximum(self.a, self.b) + self.r
        return np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )

    def intersect(self, o: np.ndarray, d: np.ndarray) -> Hit:
        # Inigo Quilez's ray-capsule intersection, vectorised over rays.
        a, b, r = np.asarray(self.a, float), np.asarray(self.b, float), self.r
        ba, oa = b - a, o - a
        baba = ba @ ba
        bard = d @ ba
        baoa = ba @ oa
        rdoa = d @ oa
        oaoa = oa @ oa
        qa = baba - bard * bard
        qb = baba * rdoa - baoa * bard
        qc = baba * oaoa - baoa * baoa - r * r * baba
        h = qb * qb - qa * qc
        t = np.full(len(d), np.inf)
        with np.errstate(invalid="ignore", divide="ignore"):
            t_body = (-qb - np.sqrt(np.maximum(h, 0))) / np.where(np.abs(qa) < 1e-12, 1e-12, qa)
            y = baoa + t_body * bard
            body = (h >= 0) & (y > 0) & (y < baba) & (t_body > _EPS)
            t[body] = t_body[body]
            # Caps: the sphere at the end the body test fell off.
            rest = (h >= 0) & ~body
            oc = np.where((y <= 0)[:, None], oa, o - b)
            cb = np.einsum("ij,ij->i", d, oc)
            cc = np.einsum("ij,ij->i", oc, oc) - r * r
            ch = cb * cb - cc
            t_cap = -cb - np.sqrt(np.maximum(ch, 0))
            cap = rest & (ch > 0) & (t_cap > _EPS)
            t[cap] = t_cap[cap]
        hit = np.isfinite(t)
        p = o + d * np.where(hit, t, 0)[:, None]
        s = np.clip(((p - a) @ ba) / baba, 0, 1)
        n = p - (a + s[:, None] * ba)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        angle = np.arctan2(n[:, 1], n[:, 0])
        uv = np.stack([angle * r, p[:, 2]], axis=1)
        return Hit(t, n, uv, np.where(hit, 0, -1))


@dataclass
class Sphere:
    center: np.ndarray
    r: float
    texture: int = 0

    def corners(self) -> np.ndarray:
        c = np.asarray(self.center, float)
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        return c + self.r * signs

    def intersect(self, o: np.ndarray, d: np.ndarray) -> Hit:
        c = np.asarray(self.center, float)
        oc = o - c
        b = d @ oc
        cc = oc @ oc - self.r**2
        h = b * b - cc
        t = -b - np.sqrt(np.maximum(h, 0))
        hit = (h > 0) & (t > _EPS)
        t = np.where(hit, t, np.inf)
        p = o + d * np.where(hit, t, 0)[:, None]
        n = (p - c) / self.r
        uv = np.stack([np.arctan2(n[:, 1], n[:, 0]) * self.r, p[:, 2]], axis=1)
        return Hit(t, n, uv, np.where(hit, 0, -1))
