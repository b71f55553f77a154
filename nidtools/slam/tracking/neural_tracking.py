"""Neural tracking steps: Adam on the paper's tracking loss against the frozen map.

Eq. 6 of the paper, ``L_g_var + lambda_pt L_p`` on ``N_t`` random pixels, moves a pose
(given by any front-end, or the constant-velocity guess with
``slam.tracking.prealign=false``, as NICE-SLAM and NID-SLAM track) to where the map
renders the frame best. Off by default (``slam.tracking.neural_iters: 0``): on TUM
fr1/rpy, 5 steps raised ATE RMSE from 2.66 cm to 3.11 cm and doubled tracking time.
"""

from __future__ import annotations

import numpy as np
import torch

from nidtools.camera import PinholeCamera
from nidtools.config import RenderConfig, TrackingConfig
from nidtools.geometry import orthonormalize_pose, se3_exp_torch
from nidtools.slam.mapping.maps import SceneMap
from nidtools.slam.mapping.rays import pixel_rays
from nidtools.slam.mapping.render import RayBatch, render, sample_depths


def refine_pose(
    nmap: SceneMap,
    T0: np.ndarray,
    color_rgb: np.ndarray,
    depth_m: np.ndarray,
    camera: PinholeCamera,
    cfg: TrackingConfig,
    rc: RenderConfig,
    generator: torch.Generator,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    """``cfg.neural_iters`` Adam steps of L_g_var + lambda_pt L_p on the pose (the map
    is frozen); returns the best pose seen (4, 4) and the last loss (NaN if none)."""
    valid = np.flatnonzero(depth_m.reshape(-1) > 0)
    if valid.size < 50:
        return T0, float("nan")
    for p in nmap.parameters():
        p.requires_grad_(False)
    xi = torch.zeros(1, 6, dtype=torch.float32, requires_grad=True)
    opt = torch.optim.Adam([xi], lr=cfg.lr)
    T0_t = torch.tensor(T0, dtype=torch.float32)
    W = camera.width
    loss_value = float("nan")
    best = (np.inf, T0)
    try:
        for _ in range(cfg.neural_iters):
            pick = valid[rng.integers(0, valid.size, cfg.n_rays)]
            v, u = np.divmod(pick, W)
            T = se3_exp_torch(xi)[0] @ T0_t
            o, d = pixel_rays(
                camera,
                T,
                torch.tensor(u, dtype=torch.float32),
                torch.tensor(v, dtype=torch.float32),
            )
            depth = torch.tensor(depth_m.reshape(-1)[pick])
            color = torch.tensor(color_rgb.reshape(-1, 3)[pick], dtype=torch.float32) / 255
            z = sample_depths(
                depth, rc.near_m, depth * rc.far_factor, rc.n_strat, rc.n_surf, rc.tau3_m, generator
            )
            out = render(nmap, RayBatch(o, d), z, drop_outside=rc.drop_outside)
            l_g = ((out.depth - depth).abs() / torch.sqrt(out.depth_var.detach() + 1e-6)).mean()
            assert out.color is not None  # rendered with colour
            loss = l_g + cfg.lambda_pt * (out.color - color).abs().mean()
            if not torch.isfinite(loss):
                break
            loss_value = float(loss.detach())
            if loss_value < best[0]:
                best = (loss_value, (se3_exp_torch(xi.detach())[0] @ T0_t).double().numpy())
            opt.zero_grad()
            loss.backward()
            opt.step()
    finally:
        for p in nmap.parameters():
            p.requires_grad_(True)
    return orthonormalize_pose(best[1]), loss_value
