"""Camera rays of pixels, in world coordinates, differentiable with respect to the pose."""

from __future__ import annotations

import torch

from nidtools.camera import PinholeCamera


def pixel_rays(
    camera: PinholeCamera, T_world_cam: torch.Tensor, u: torch.Tensor, v: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Origins (R, 3) and z-scaled directions (R, 3) of pixels (u, v) (R,).

    Args:
        T_world_cam: (4, 4) one pose for all pixels, or (R, 4, 4) one per pixel.
        u, v: pixel coordinates (column, row), float; centres at integers.

    Directions have camera-frame z = 1: a point at ray parameter t has z-depth t.
    """
    d_cam = torch.stack(
        [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, torch.ones_like(u)], dim=-1
    )
    if T_world_cam.dim() == 2:
        R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
        return t.expand(u.shape[0], 3), d_cam @ R.T
    R, t = T_world_cam[:, :3, :3], T_world_cam[:, :3, 3]
    return t, (R @ d_cam[..., None])[..., 0]
