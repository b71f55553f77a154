"""SE(3) in torch, differentiable, for optimising camera poses.

A pose is updated by a left perturbation ``T = exp(xi) @ T0`` with the twist
``xi = (rho, phi)`` (translation part first), as :func:`nidtools.geometry.se3_exp`
does in numpy. Batched: ``xi`` is (B, 6), poses (B, 4, 4).
"""

from __future__ import annotations

import torch


def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[:, 0])
    x, y, w = v[:, 0], v[:, 1], v[:, 2]
    return torch.stack(
        [torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)], -2
    )


def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """(B, 4, 4) transforms of twists (B, 6); exact and smooth at zero."""
    rho, phi = xi[:, :3], xi[:, 3:]
    theta2 = (phi * phi).sum(-1, keepdim=True)[..., None]  # (B, 1, 1)
    theta = torch.sqrt(theta2 + 1e-24)
    K = _skew(phi)
    K2 = K @ K
    small = theta2 < 1e-8
    # Taylor series near zero keep the gradients finite.
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp(min=1e-24))
    c = torch.where(
        small, 1 / 6 - theta2 / 120, (theta - torch.sin(theta)) / (theta2 * theta).clamp(min=1e-36)
    )
    eye = torch.eye(3, dtype=xi.dtype).expand_as(K)
    R = eye + a * K + b * K2
    V = eye + b * K + c * K2
    T = torch.zeros(xi.shape[0], 4, 4, dtype=xi.dtype)
    T[:, :3, :3] = R
    T[:, :3, 3] = (V @ rho[..., None])[..., 0]
    T[:, 3, 3] = 1
    return T
