"""Reconstruction metrics, NICE-SLAM's protocol (``src/tools/eval_recon.py``).

* Sample ``samples`` points uniformly by area on each mesh surface (trimesh's
  ``sample_surface``), the reconstruction's then the ground truth's from one numpy
  generator seeded with ``seed``: independent samples, as in NICE-SLAM, but the same
  numbers on every run.
* **Accuracy** (cm): mean distance from each reconstruction sample to its nearest
  ground-truth sample; **completion** (cm): the reverse; **completion ratio** (%):
  share of ground-truth samples closer than ``completion_threshold_m`` (5 cm) to the
  nearest reconstruction sample. Nearest neighbours by scipy's ``cKDTree``.
* Optional **culling** first: only the faces of the reconstruction that some
  ground-truth camera sees are measured, so the map is not charged for space no
  camera looked at. A vertex is seen by a camera when it lies in front of it (depth
  above ``cull_near_m``, below ``cull_far_m``) and projects inside the image
  (``-0.5 <= u < W - 0.5``, the same for ``v``, with pixel centres at integers); a
  face is kept when ``any`` of its vertices is seen by some camera (NICE-SLAM's rule)
  or, with ``cull_rule: all``, all of them. There is no occlusion test (Co-SLAM adds
  one; NICE-SLAM does not).
* **Depth L1** (cm): depth rendered from both meshes (:mod:`nidtools.evaluate.render`;
  the reconstruction as measured, so culled when culling is on) at ground-truth views
  evenly spaced along the trajectory; per view the mean
  ``|D_rec - D_gt|`` over pixels where both meshes are seen, then the mean over views
  (NICE-SLAM averages per image too, but renders random views inside the scene).

Distances are in metres inside, reported in cm and %.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nidtools.artifacts.mesh_file import read_mesh
from nidtools.camera import PinholeCamera
from nidtools.config import EvaluateConfig
from nidtools.errors import ArtifactError, ConfigError, EvaluationError
from nidtools.geometry import check_shape

log = logging.getLogger(__name__)

#: Vertex-camera projections computed at once while culling (bounds memory).
_CULL_CHUNK = 1 << 20


def load_mesh(path: Path, what: str = "mesh"):
    """A ``trimesh.Trimesh`` from a PLY/OBJ/... file, vertices as stored (no merging).

    Raises:
        ArtifactError: missing or unreadable file, or a file without faces (a point
            cloud) or without surface area.
    """
    mesh = read_mesh(path, what)
    if len(mesh.faces) == 0:
        raise ArtifactError(f"{what} {path} has no faces (a point cloud?): it needs a surface")
    if not np.isfinite(mesh.vertices).all():
        raise ArtifactError(f"{what} {path} has NaN or inf vertices")
    if not mesh.area > 0:
        raise ArtifactError(f"{what} {path} has no surface area")
    return mesh


def sample_surface(mesh, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) float64 points uniform by area on the mesh (trimesh's sampler)."""
    import trimesh

    points, _ = trimesh.sample.sample_surface(mesh, int(count), seed=rng)
    return np.asarray(points, dtype=np.float64)


def frustum_visibility(
    points_world: np.ndarray,
    T_world_cam: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    near_m: float = 0.0,
    far_m: float | None = None,
) -> np.ndarray:
    """(N,) bool: points inside at least one camera's viewing frustum.

    Args:
        points_world: (N, 3) points, world frame.
        T_world_cam: (P, 4, 4) camera-to-world poses.
        K: (3, 3) intrinsics; ``width``, ``height`` in pixels.
        near_m, far_m: depth range (``far_m`` ``None``: unbounded).
    """
    check_shape(points_world, (None, 3), "points_world")
    check_shape(T_world_cam, (None, 4, 4), "T_world_cam")
    camera = PinholeCamera(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    pts = np.asarray(points_world, dtype=np.float64)
    seen = np.zeros(len(pts), dtype=bool)
    per_chunk = max(1, _CULL_CHUNK // max(len(pts), 1))
    for s in range(0, len(T_world_cam), per_chunk):
        T = np.asarray(T_world_cam[s : s + per_chunk])
        seen |= camera.sees(pts, T, near_m=max(near_m, 0.0), far_m=far_m).any(axis=0)
    return seen


def cull_mesh(mesh, T_world_cam, K, width, height, near_m=0.0, far_m=None, rule="any"):
    """The mesh with only the faces that the cameras see (see module doc); same vertices.

    Returns:
        ``(culled_mesh, kept_share)``: a new ``trimesh.Trimesh`` and the share of
        faces kept.

    Raises:
        EvaluationError: no face is seen by any camera (wrong poses or intrinsics).
    """
    import trimesh

    seen = frustum_visibility(mesh.vertices, T_world_cam, K, width, height, near_m, far_m)
    per_face = seen[mesh.faces]
    keep = per_face.any(axis=1) if rule == "any" else per_face.all(axis=1)
    if not keep.any():
        raise EvaluationError(
            f"culling removed every face: none of the {len(mesh.faces)} faces is seen by the "
            f"{len(T_world_cam)} ground-truth cameras; check --gt-traj (camera-to-world, "
            f"the mesh's frame) and the intrinsics ({width}x{height}, fx {K[0, 0]:g})"
        )
    culled = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces[keep], process=False)
    return culled, float(keep.mean())


def depth_l1(
    mesh_rec, mesh_gt, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int
) -> tuple[float, int]:
    """Depth L1 in metres over the given (P, 4, 4) views (see module doc).

    Returns:
        ``(l1_m, views_used)``: views where neither mesh is seen are skipped.

    Raises:
        EvaluationError: no view sees both meshes.
    """
    from nidtools.evaluate.render import render_depth

    per_view = []
    for T in T_world_cam:
        d_rec = render_depth(mesh_rec.vertices, mesh_rec.faces, T, K, width, height)
        d_gt = render_depth(mesh_gt.vertices, mesh_gt.faces, T, K, width, height)
        both = (d_rec > 0) & (d_gt > 0)
        if both.any():
            per_view.append(float(np.abs(d_rec[both].astype(np.float64) - d_gt[both]).mean()))
    if not per_view:
        raise EvaluationError(
            f"Depth L1: none of the {len(T_world_cam)} views sees both meshes; check "
            f"--gt-traj and the intrinsics"
        )
    if len(per_view) < len(T_world_cam):
        log.warning(
            "Depth L1: %d of %d views see no surface of both meshes and were skipped",
            len(T_world_cam) - len(per_view),
            len(T_world_cam),
        )
    return float(np.mean(per_view)), len(per_view)


@dataclass(frozen=True)
class ReconstructionResult:
    """Reconstruction metrics and how they were taken.

    Attributes:
        accuracy_cm: mean distance reconstruction -> ground truth samples.
        completion_cm: mean distance ground truth -> reconstruction samples.
        completion_ratio_pct: % of ground-truth samples within the threshold.
        depth_l1_cm: Depth L1, or ``None`` when not asked for.
        samples, seed, threshold_m: the sampling and the completion threshold.
        culled: whether the reconstruction was culled; ``kept_face_share``, the share
            of its faces kept (1.0 when not culled); ``cull_views``, cameras used.
        depth_l1_views: views that entered Depth L1.
    """

    mesh: str
    gt_mesh: str
    accuracy_cm: float
    completion_cm: float
    completion_ratio_pct: float
    depth_l1_cm: float | None
    samples: int
    seed: int
    threshold_m: float
    culled: bool
    kept_face_share: float
    cull_views: int
    depth_l1_views: int

    def to_dict(self) -> dict:
        return {
            "mesh": self.mesh,
            "gt_mesh": self.gt_mesh,
            "accuracy_cm": self.accuracy_cm,
            "completion_cm": self.completion_cm,
            "completion_ratio_pct": self.completion_ratio_pct,
            "depth_l1_cm": self.depth_l1_cm,
            "samples": self.samples,
            "seed": self.seed,
            "completion_threshold_m": self.threshold_m,
            "culled": self.culled,
            "kept_face_share": self.kept_face_share,
            "cull_views": self.cull_views,
            "depth_l1_views": self.depth_l1_views,
        }


def surface_distances(
    points_rec: np.ndarray, points_gt: np.ndarray, threshold_m: float
) -> tuple[float, float, float]:
    """``(accuracy_m, completion_m, completion_ratio)`` of two (N, 3) sample sets."""
    from scipy.spatial import cKDTree

    check_shape(points_rec, (None, 3), "points_rec")
    check_shape(points_gt, (None, 3), "points_gt")
    # Sliding-midpoint trees (no median balancing, no node shrinking): the same exact
    # nearest neighbours, but far faster where a sample's nearest neighbour is far away
    # (a missing part of the scene): 0.3 s instead of 3 s for half a sphere.
    kw = {"balanced_tree": False, "compact_nodes": False}
    d_rec_to_gt, _ = cKDTree(points_gt, **kw).query(points_rec, workers=-1)
    d_gt_to_rec, _ = cKDTree(points_rec, **kw).query(points_gt, workers=-1)
    return (
        float(np.mean(d_rec_to_gt)),
        float(np.mean(d_gt_to_rec)),
        float(np.mean(d_gt_to_rec < threshold_m)),
    )


def evaluate_reconstruction(
    mesh_path: Path,
    gt_mesh_path: Path,
    cfg: EvaluateConfig,
    gt_poses: np.ndarray | None = None,
    camera=None,
) -> ReconstructionResult:
    """NICE-SLAM's 3D metrics (and Depth L1 when ``cfg.depth_l1_views > 0``).

    Args:
        mesh_path: the reconstruction.
        gt_mesh_path: the ground-truth mesh, in the same world frame.
        cfg: the ``evaluate`` config section.
        gt_poses: (P, 4, 4) ground-truth camera-to-world poses, for culling and Depth L1.
        camera: a :class:`nidtools.camera.PinholeCamera` (undistorted intrinsics), needed
            with ``gt_poses``.

    Raises:
        ArtifactError: a mesh cannot be used.
        ConfigError: bad sample count, threshold or cull settings.
        EvaluationError: culling leaves nothing, or Depth L1 without poses.
    """
    if cfg.samples < 1:
        raise ConfigError(f"evaluate.samples must be >= 1, got {cfg.samples}")
    if not cfg.completion_threshold_m > 0:
        raise ConfigError(
            f"evaluate.completion_threshold_m must be positive, got {cfg.completion_threshold_m}"
        )
    if cfg.cull_stride < 1:
        raise ConfigError(f"evaluate.cull_stride must be >= 1, got {cfg.cull_stride}")
    if cfg.depth_l1_views < 0:
        raise ConfigError(f"evaluate.depth_l1_views must be >= 0, got {cfg.depth_l1_views}")
    if cfg.depth_l1_views and gt_poses is None:
        raise EvaluationError("Depth L1 renders at ground-truth views: give --gt-traj")
    cull = cfg.cull and gt_poses is not None
    if (cull or cfg.depth_l1_views) and camera is None:
        raise EvaluationError(
            "culling and Depth L1 need intrinsics: give --frames-file run/frames.h5 or set "
            "dataset.camera or dataset.intrinsics (or --no-cull)"
        )
    rec = load_mesh(mesh_path, "mesh")
    gt = load_mesh(gt_mesh_path, "ground-truth mesh")
    kept, views = 1.0, 0
    if cull:
        assert gt_poses is not None  # cull is False without poses
        poses = gt_poses[:: cfg.cull_stride]
        rec, kept = cull_mesh(
            rec,
            poses,
            camera.K,
            camera.width,
            camera.height,
            cfg.cull_near_m,
            cfg.cull_far_m,
            cfg.cull_rule,
        )
        views = len(poses)
    rng = np.random.default_rng(cfg.seed)
    points_rec = sample_surface(rec, cfg.samples, rng)
    points_gt = sample_surface(gt, cfg.samples, rng)
    acc, comp, ratio = surface_distances(points_rec, points_gt, cfg.completion_threshold_m)
    l1, l1_views = None, 0
    if cfg.depth_l1_views:
        assert gt_poses is not None  # Depth L1 without poses was refused above
        idx = np.unique(np.linspace(0, len(gt_poses) - 1, cfg.depth_l1_views).round().astype(int))
        l1_m, l1_views = depth_l1(rec, gt, gt_poses[idx], camera.K, camera.width, camera.height)
        l1 = 100 * l1_m
    return ReconstructionResult(
        mesh=str(mesh_path),
        gt_mesh=str(gt_mesh_path),
        accuracy_cm=100 * acc,
        completion_cm=100 * comp,
        completion_ratio_pct=100 * ratio,
        depth_l1_cm=l1,
        samples=cfg.samples,
        seed=cfg.seed,
        threshold_m=cfg.completion_threshold_m,
        culled=cull,
        kept_face_share=kept,
        cull_views=views,
        depth_l1_views=l1_views,
    )
