"""Volume rendering of the neural map along camera rays (paper eq. 3, NICE-SLAM weights).

Per ray, ``M_strat`` stratified samples between ``near`` and ``far`` plus ``M_surf``
samples within ``tau3`` of the surface (the measured depth where valid, else the
depth a first stratified pass renders). Samples outside the map's box are dropped
before any network runs (they get occupancy 0). With occupancies ``o_i`` sorted
along the ray, the map gives the weights (:meth:`SceneMap.ray_weights
<nidtools.slam.mapping.maps.base.SceneMap.ray_weights>`; the grids: ``w_i = o_i prod_{j<i}
(1 - o_j)``);

    D = sum_i w_i d_i,   C = sum_i w_i c_i,   Var(D) = sum_i w_i (d_i - D)^2.

Following NICE-SLAM, the sums are *not* divided by ``sum_i w_i`` (the paper's eq. 3
divides): the unnormalised form makes a ray that sees no surface render depth 0,
so the depth loss itself teaches the map that free space is empty; normalised,
faint occupancy anywhere along the ray would render a plausible depth.

Depths are z-depths: ray directions have camera-frame z = 1, so ``d_i`` compares
with depth images directly. Shapes: R rays, S samples per ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nidtools.slam.mapping.maps import Detail, SceneMap


@dataclass
class RayBatch:
    """Rays in world coordinates.

    Attributes:
        origins: (R, 3) camera centres.
        dirs: (R, 3) directions scaled so that one unit advances z-depth by 1 m.
    """

    origins: torch.Tensor
    dirs: torch.Tensor


@dataclass
class RenderResult:
    depth: torch.Tensor  # (R,)
    color: torch.Tensor | None  # (R, 3)
    depth_var: torch.Tensor  # (R,)
    acc: torch.Tensor  # (R,) sum of weights
    occupancy: torch.Tensor  # (R, S), at the sample depths given


def sample_depths(
    depth: torch.Tensor,
    near: float,
    far: float | torch.Tensor,
    n_strat: int,
    n_surf: int,
    tau3: float,
    generator: torch.Generator | None,
    fallback_depth: torch.Tensor | None = None,
) -> torch.Tensor:
    """(R, S) sorted sample depths.

    Stratified samples are jittered inside their bins when ``generator`` is given
    (training), centred otherwise. Surface samples spread evenly over
    [d - tau3, d + tau3] around the measured depth, or ``fallback_depth`` where the
    measurement is invalid; rays with neither get stratified samples only (their
    surface samples are extra stratified ones).
    """
    R = depth.shape[0]
    bins = torch.arange(n_strat, dtype=depth.dtype)
    jitter = (
        torch.rand(R, n_strat, generator=generator, dtype=depth.dtype)
        if generator is not None
        else torch.full((R, n_strat), 0.5, dtype=depth.dtype)
    )
    far = torch.as_tensor(far, dtype=depth.dtype).expand(R)[:, None]  # per ray, or one for all
    far = torch.clamp(far, min=near + 1e-3)
    z_strat = near + (far - near) * (bins[None] + jitter) / n_strat
    if n_surf == 0:
        return z_strat
    centre = depth
    if fallback_depth is not None:
        centre = torch.where(depth > 0, depth, fallback_depth)
    offsets = torch.linspace(-tau3, tau3, n_surf, dtype=depth.dtype)
    z_surf = centre[:, None] + offsets[None]
    no_surface = centre <= 0
    if no_surface.any():
        k = int(no_surface.sum())
        u = (
            torch.rand(k, n_surf, generator=generator, dtype=depth.dtype)
            if generator is not None
            else torch.linspace(0, 1, n_surf, dtype=depth.dtype).expand(k, n_surf)
        )
        z_surf = z_surf.clone()
        z_surf[no_surface] = near + (far[no_surface] - near) * u
    z = torch.cat([z_strat, z_surf.clamp(min=1e-3)], dim=1)
    return torch.sort(z, dim=1).values


def render(
    nmap: SceneMap,
    rays: RayBatch,
    z: torch.Tensor,
    detail: Detail = None,
    with_color: bool = True,
    drop_outside: bool = True,
) -> RenderResult:
    """Render depth, colour and depth variance of rays at sample depths z (R, S).

    ``detail``: the map's level of detail (None: everything). With ``drop_outside``
    false (an ablation), samples outside the map are decoded too (the grids: from the
    features at the box's border).
    """
    R, S = z.shape
    pts = rays.origins[:, None, :] + rays.dirs[:, None, :] * z[..., None]  # (R, S, 3)
    flat = pts.reshape(-1, 3)
    inside = nmap.contains(flat)
    if not drop_outside or bool(
        inside.all()
    ):  # the usual case once the map covers the view: no scatter
        field, rgb = nmap.query(flat, detail, with_color)
        occ = nmap.to_occupancy(field)
    else:
        occ = torch.zeros(R * S, dtype=z.dtype)
        rgb = torch.zeros(R * S, 3, dtype=z.dtype) if with_color else None
        keep = inside.nonzero().squeeze(1)
        if keep.numel():
            field, col = nmap.query(flat[keep], detail, with_color)
            occ = occ.index_put((keep,), nmap.to_occupancy(field))
            if rgb is not None and col is not None:
                rgb = rgb.index_put((keep,), col)
    occ = occ.view(R, S)
    w = nmap.ray_weights(occ)  # by default w_i = o_i * prod_{j<i} (1 - o_j)
    depth = (w * z).sum(1)
    var = (w * (z - depth[:, None]) ** 2).sum(1)
    color = (w[..., None] * rgb.view(R, S, 3)).sum(1) if rgb is not None else None
    return RenderResult(depth, color, var, w.sum(1), occ)
