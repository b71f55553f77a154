"""Mapping: optimise grids, decoders and keyframe poses on sampled rays (paper eq. 5).

Each round samples N rays over K frames (the current one and keyframes that overlap
it), renders them and minimises ``L_g + lambda_p L_p`` (eq. 4-5), plus the map's own
term on the samples (:meth:`SceneMap.geometry_loss
<nidtools.slam.mapping.maps.base.SceneMap.geometry_loss>`; the grids: our direct occupancy term,
``mapping.free_space_weight``).

Each step's level of detail comes from the map (:meth:`SceneMap.schedule
<nidtools.slam.mapping.maps.base.SceneMap.schedule>`): the grids build the first round's map
coarse to fine, as NICE-SLAM does; later rounds use everything with colour. With
``slam.mapping.refine_poses``, keyframe poses join the optimisation (eq. 5) in later
rounds; the oldest keyframe stays fixed so the map cannot drift as a whole.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from nidtools.camera import PinholeCamera
from nidtools.config import MappingConfig, RenderConfig
from nidtools.geometry import se3_exp_torch
from nidtools.jit import njit
from nidtools.slam.mapping.adam import FusedAdam
from nidtools.slam.mapping.maps import SceneMap
from nidtools.slam.mapping.rays import pixel_rays
from nidtools.slam.mapping.render import RayBatch, render, sample_depths


@dataclass
class MapSource:
    """A frame the map learns from: colour (H, W, 3) uint8, depth (H, W) float32 with
    0 = excluded, the flat indices of its valid pixels, and its pose (4, 4)."""

    color_rgb: np.ndarray
    depth_m: np.ndarray
    valid_flat: np.ndarray
    T_world_cam: np.ndarray
    refine: bool = False
    """Whether this round may refine its pose."""
    cdf: np.ndarray | None = None
    """Cumulative sampling weights of ``valid_flat`` (see :func:`area_cdf`), or None to
    draw every valid pixel alike."""


def area_cdf(depth_m: np.ndarray, valid_flat: np.ndarray) -> np.ndarray:
    """(len(valid_flat),) float64 cumulative ``depth^2`` over the valid pixels.

    A pixel at depth z sees about z^2 times the surface a pixel at 1 m sees (facing the
    camera), so drawing pixels with probability proportional to z^2 spreads the rays
    evenly over the surface instead of over the image: far walls, which few pixels
    cover, get their share (``slam.mapping.pixel_sampling: area``).
    """
    return _cumulative_squares(depth_m.reshape(-1), valid_flat)


@njit
def _cumulative_squares(depth_flat: np.ndarray, valid_flat: np.ndarray) -> np.ndarray:
    """Running float64 sum of ``depth_flat[i]^2`` over the indices ``valid_flat``, in
    order (numpy's cumsum of the squares, in one pass instead of four)."""
    out = np.empty(valid_flat.size)
    total = 0.0
    for j in range(valid_flat.size):
        z = np.float64(depth_flat[valid_flat[j]])
        total += z * z
        out[j] = total
    return out


@dataclass
class MapRoundStats:
    depth_l1_m: float
    """Mean depth L1 of the steps taken (metres)."""
    color_l1: float
    skipped_steps: int
    pose_updates: list[np.ndarray]
    """Refined poses of the sources with ``refine`` (same order), or empty."""


class Mapper:
    """Owns the map's optimiser; call :meth:`round` with the frames to learn from."""

    def __init__(
        self, nmap: SceneMap, camera: PinholeCamera, cfg: MappingConfig, render_cfg: RenderConfig
    ):
        self.nmap = nmap
        self.camera = camera
        self.cfg = cfg
        self.render_cfg = render_cfg
        self.optimizer = self._make_optimizer()

    def _make_optimizer(self) -> FusedAdam:
        groups = self.nmap.param_groups()
        # Dense Adam on the grids: a lazy update of only the rows a step touched was
        # measured too (as torch's SparseAdam): 15% faster on TUM fr1/rpy's map, 10%
        # slower on the synthetic room, where a step touches most rows. torch's own
        # fused Adam, without torch.optim's start (nidtools.slam.mapping.adam).
        return FusedAdam(
            [
                {"params": groups["features"], "lr": self.cfg.lr_grid},
                {"params": groups["decoders"], "lr": self.cfg.lr_decoder},
            ]
        )

    def rebuild_optimizer(self) -> None:
        """After the map grew (new tensors), start its optimiser afresh."""
        self.optimizer = self._make_optimizer()

    def optimizer_state(self) -> dict:
        return self.optimizer.state_dict()

    def load_optimizer_state(self, state: dict) -> None:
        self.optimizer.load_state_dict(state)

    def _sample(self, sources: list[MapSource], n_rays: int, rng: np.random.Generator):
        per = np.full(len(sources), n_rays // len(sources))
        per[: n_rays - per.sum()] += 1
        us, vs, ds, cs, owner = [], [], [], [], []
        W = self.camera.width
        for k, (src, n) in enumerate(zip(sources, per, strict=True)):
            # With replacement: a few hundred of ~10^5 pixels rarely repeat, and drawing
            # without replacement would permute the whole index array every step.
            if src.cdf is not None:  # by area: inverse transform of the cumulative weights
                draw = np.searchsorted(src.cdf, rng.random(int(n)) * src.cdf[-1], side="right")
                pick = src.valid_flat[np.minimum(draw, src.valid_flat.size - 1)]
            else:
                pick = src.valid_flat[rng.integers(0, src.valid_flat.size, int(n))]
            v, u = np.divmod(pick, W)
            us.append(u)
            vs.append(v)
            ds.append(src.depth_m.reshape(-1)[pick])
            cs.append(src.color_rgb.reshape(-1, 3)[pick])
            owner.append(np.full(int(n), k))
        f32 = torch.float32
        return (
            torch.tensor(np.concatenate(us), dtype=f32),
            torch.tensor(np.concatenate(vs), dtype=f32),
            torch.tensor(np.concatenate(ds), dtype=f32),
            torch.tensor(np.concatenate(cs), dtype=f32) / 255.0,
            torch.tensor(np.concatenate(owner), dtype=torch.long),
        )

    def round(
        self,
        sources: list[MapSource],
        iterations: int,
        first: bool,
        generator: torch.Generator,
        rng: np.random.Generator,
        progress: Callable[[int, int], None] | None = None,
    ) -> MapRoundStats:
        """Optimise the map (and refinable poses) for ``iterations`` steps; ``progress``
        is called with (steps done, steps) after each step."""
        cfg, rc = self.cfg, self.render_cfg
        sources = [s for s in sources if s.valid_flat.size > 0]
        if not sources or iterations <= 0:
            return MapRoundStats(float("nan"), float("nan"), 0, [])
        poses0 = torch.tensor(np.stack([s.T_world_cam for s in sources]), dtype=torch.float32)
        refine = torch.tensor([s.refine for s in sources])
        use_poses = cfg.refine_poses and not first and bool(refine.any())
        xi = torch.zeros(len(sources), 6, requires_grad=use_poses)
        pose_opt = torch.optim.Adam([xi], lr=cfg.lr_pose) if use_poses else None
        l_g_sum = l_p_sum = 0.0
        n_l_p = skipped = 0
        for step, (detail, with_color) in enumerate(self.nmap.schedule(iterations, first)):
            if progress is not None:
                progress(step, iterations)
            u, v, depth, color, owner = self._sample(sources, cfg.n_rays, rng)
            if use_poses:
                delta = se3_exp_torch(xi * refine[:, None].float())
                T = (delta @ poses0)[owner]
            else:
                T = poses0[owner]
            o, d = pixel_rays(self.camera, T, u, v)
            z = sample_depths(
                depth, rc.near_m, depth * rc.far_factor, rc.n_strat, rc.n_surf, rc.tau3_m, generator
            )
            out = render(self.nmap, RayBatch(o, d), z, detail, with_color, rc.drop_outside)
            l_g = (out.depth - depth).abs().mean()
            loss = l_g
            if with_color:
                l_p = (out.color - color).abs().mean()
                loss = loss + cfg.lambda_p * l_p
                l_p_sum += float(l_p.detach())
                n_l_p += 1
            extra = self.nmap.geometry_loss(out.occupancy, z, depth, cfg, rc)
            if extra is not None:  # what the map supervises on the samples themselves
                loss = loss + extra
            self.optimizer.zero_grad()
            if pose_opt is not None:
                pose_opt.zero_grad(set_to_none=True)
            if not torch.isfinite(loss):
                skipped += 1  # a diverging step never reaches the parameters
                continue
            loss.backward()
            self.optimizer.step()
            if pose_opt is not None:
                pose_opt.step()
            l_g_sum += float(l_g.detach())
        if progress is not None:
            progress(iterations, iterations)
        done = iterations - skipped
        updates = []
        if use_poses:
            with torch.no_grad():
                delta_np = se3_exp_torch(xi * refine[:, None].float()).double().numpy()
            # Apply the small update in float64, so poses do not lose precision per round.
            updates = [delta_np[k] @ s.T_world_cam for k, s in enumerate(sources) if s.refine]
        return MapRoundStats(
            depth_l1_m=l_g_sum / max(done, 1),
            color_l1=l_p_sum / max(n_l_p, 1) if n_l_p else float("nan"),
            skipped_steps=skipped,
            pose_updates=updates,
        )
