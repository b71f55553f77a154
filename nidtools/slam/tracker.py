"""Tracking: a dense RGB-D pre-alignment to the last keyframe, then neural refinement.

Hundreds of Adam steps on a rendering loss from a constant-velocity guess (NICE-SLAM)
are slow on a CPU and fragile under fast rotation. So each frame is first aligned
coarse-to-fine by Gauss-Newton (:mod:`nidtools.slam.odometry`) to the last keyframe,
whose pose mapping keeps refining against the map; then, optionally, a few Adam
steps of the paper's tracking loss (eq. 6: ``L_g_var + lambda_pt L_p`` on N_t
pixels) move it against the neural map itself.

Measured on TUM fr1/rpy, 200 frames (ATE RMSE with ``nid evaluate`` defaults):
frame-to-frame alignment 3.4 cm, frame-to-keyframe 2.7 cm; adding 5 neural steps
made it 3.1 cm, so they are off by default (``slam.tracking.neural_iters``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from nidtools.camera import PinholeCamera
from nidtools.config import RenderConfig, TrackingConfig
from nidtools.geometry import invert_pose, orthonormalize_pose
from nidtools.slam.lie import se3_exp
from nidtools.slam.maps import SceneMap
from nidtools.slam.odometry import AlignConfig, Level, align, build_pyramid
from nidtools.slam.rays import pixel_rays
from nidtools.slam.render import RayBatch, render, sample_depths


@dataclass
class TrackResult:
    T_world_cam: np.ndarray
    T_ref_cur: np.ndarray
    """The same pose relative to the reference keyframe (what the alignment measured)."""
    overlap: float
    """Share of the frame's valid pixels matched in the reference keyframe."""
    neural_loss: float | None
    hessian: np.ndarray | None = None
    """(6, 6) information of ``T_ref_cur`` from the alignment (see
    :class:`~nidtools.slam.odometry.AlignResult`), or None."""


class Tracker:
    """Per-frame pose estimation. State: the reference keyframe's pyramid and the
    last two poses (constant-velocity model)."""

    def __init__(self, camera: PinholeCamera, cfg: TrackingConfig, render_cfg: RenderConfig):
        self.camera = camera
        self.cfg = cfg
        self.render_cfg = render_cfg
        self.align_cfg = AlignConfig.from_tracking(cfg)
        probe = [0] * (len(cfg.iterations) - 1) + [1]
        self._probe_cfg = replace(self.align_cfg, iterations=tuple(probe))
        self.ref_pyramid: list[Level] | None = None
        self.ref_keyframe: int = -1
        self.prev: np.ndarray | None = None
        self.velocity = np.eye(4)

    def pyramid(
        self, color_rgb: np.ndarray, depth_m: np.ndarray, dynamic: np.ndarray | None = None
    ) -> list[Level]:
        return build_pyramid(
            color_rgb, depth_m, self.camera, self.cfg.pyramid_levels, self.cfg.first_level, dynamic
        )

    def set_reference(self, keyframe_index: int, pyramid: list[Level]) -> None:
        self.ref_keyframe = keyframe_index
        self.ref_pyramid = pyramid

    def predict(self) -> np.ndarray:
        """Constant-velocity guess of the next pose (world frame)."""
        assert self.prev is not None, "no pose tracked yet"
        return orthonormalize_pose(self.prev @ self.velocity)

    def accept(self, T_world_cam: np.ndarray) -> None:
        """Record a tracked pose for the motion model."""
        if self.prev is not None:
            self.velocity = orthonormalize_pose(invert_pose(self.prev) @ T_world_cam)
        self.prev = T_world_cam.copy()

    def track(
        self,
        pyramid: list[Level],
        T_world_ref: np.ndarray,
        nmap: SceneMap | None,
        color_rgb: np.ndarray,
        depth_m: np.ndarray,
        generator: torch.Generator,
        rng: np.random.Generator,
    ) -> TrackResult:
        """Pose of the current frame.

        Args:
            pyramid: the current frame's pyramid (dynamic pixels already excluded).
            T_world_ref: the reference keyframe's (refined) pose.
            nmap: the neural map for the refinement steps (None skips them).
        """
        assert self.ref_pyramid is not None, "no reference keyframe yet"
        if self.cfg.prealign:
            init = invert_pose(T_world_ref) @ self.predict()
            res = align(self.ref_pyramid, pyramid, init, self.align_cfg)
            T = orthonormalize_pose(T_world_ref @ res.T_ref_cur)
            hessian = res.hessian
            if not np.all(np.isfinite(T)):
                T, hessian = self.predict(), None
        else:  # NICE-SLAM / NID-SLAM: the neural steps start from the motion model
            T, hessian = self.predict(), None
        loss = None
        if nmap is not None and self.cfg.neural_iters > 0:
            T, loss = self._refine(nmap, T, color_rgb, depth_m, generator, rng)
            hessian = None  # no longer what the alignment measured
        T_ref_cur = orthonormalize_pose(invert_pose(T_world_ref) @ T)
        if not self.cfg.prealign:
            # The keyframe rules need the overlap: one alignment step at the pose measures
            # it (the step itself is not kept).
            res = align(self.ref_pyramid, pyramid, T_ref_cur, self._probe_cfg)
            return TrackResult(T, T_ref_cur, res.inlier_share, loss, None)
        return TrackResult(T, T_ref_cur, res.inlier_share, loss, hessian)

    def _refine(
        self,
        nmap: SceneMap,
        T0: np.ndarray,
        color_rgb: np.ndarray,
        depth_m: np.ndarray,
        generator: torch.Generator,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, float]:
        """A few Adam steps of L_g_var + lambda_pt L_p on the pose (the map is frozen)."""
        cfg, rc = self.cfg, self.render_cfg
        valid = np.flatnonzero(depth_m.reshape(-1) > 0)
        if valid.size < 50:
            return T0, float("nan")
        for p in nmap.parameters():
            p.requires_grad_(False)
        xi = torch.zeros(1, 6, dtype=torch.float32, requires_grad=True)
        opt = torch.optim.Adam([xi], lr=cfg.lr)
        T0_t = torch.tensor(T0, dtype=torch.float32)
        W = self.camera.width
        loss_value = float("nan")
        best = (np.inf, T0)
        try:
            for _ in range(cfg.neural_iters):
                pick = valid[rng.integers(0, valid.size, cfg.n_rays)]
                v, u = np.divmod(pick, W)
                T = se3_exp(xi)[0] @ T0_t
                o, d = pixel_rays(
                    self.camera,
                    T,
                    torch.tensor(u, dtype=torch.float32),
                    torch.tensor(v, dtype=torch.float32),
                )
                depth = torch.tensor(depth_m.reshape(-1)[pick])
                color = torch.tensor(color_rgb.reshape(-1, 3)[pick], dtype=torch.float32) / 255
                z = sample_depths(
                    depth,
                    rc.near_m,
                    depth * rc.far_factor,
                    rc.n_strat,
                    rc.n_surf,
                    rc.tau3_m,
                    generator,
                )
                out = render(nmap, RayBatch(o, d), z, drop_outside=rc.drop_outside)
                l_g = ((out.depth - depth).abs() / torch.sqrt(out.depth_var.detach() + 1e-6)).mean()
                assert out.color is not None  # rendered with colour
                loss = l_g + cfg.lambda_pt * (out.color - color).abs().mean()
                if not torch.isfinite(loss):
                    break
                loss_value = float(loss.detach())
                if loss_value < best[0]:
                    best = (loss_value, (se3_exp(xi.detach())[0] @ T0_t).double().numpy())
                opt.zero_grad()
                loss.backward()
                opt.step()
        finally:
            for p in nmap.parameters():
                p.requires_grad_(True)
        return orthonormalize_pose(best[1]), loss_value
