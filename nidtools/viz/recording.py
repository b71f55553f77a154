"""Rerun recordings of a slam run: what it saw, what it masked, where it went, what it built.

One recording per run, on the timeline ``frame`` (the index in frames.h5):

* ``world/slam`` — slam's own world; its transform is the one into ``traj.txt``'s
  frame (the ground truth's, when the sequence has one), so the camera path, the
  keyframes and the map line up with ``world/mesh`` (extract-mesh's output).
* ``world/slam/camera`` — the tracked pose (camera-to-world, OpenCV axes: RDF) and its
  pinhole, with the frame's images under ``world/slam/camera/image/``: ``rgb``,
  ``depth`` (metres), ``mask`` (segmentation: 1 segmenter, 2 motion masks only) and
  ``inpainted`` (the frame with its dynamic regions repaired, where slam repaired it).
* ``world/slam/path`` — the camera centres so far; ``world/slam/keyframes`` — the
  keyframes' centres; ``world/slam/map`` — every ``viz.map_every`` frames, the map's
  points (the keyframes' static depth at their current poses, coloured).

Images are stored at ``viz.image_scale`` of their size, colour as JPEG, so a 1000-frame
640x480 run makes a file of a few hundred MB at most. The file is written under a
temporary name and renamed when the recording is complete.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import cv2
import numpy as np

from nidtools.artifacts.base import AtomicFile
from nidtools.artifacts.masks import MOTION, SEGMENTER
from nidtools.camera import PinholeCamera
from nidtools.config import VizConfig
from nidtools.errors import ConfigError

# ``world/slam/camera/image/mask`` uses masks.h5's class ids, SEGMENTER and MOTION.
CAMERA = "world/slam/camera"
IMAGE = f"{CAMERA}/image"
MAX_PATH_POINTS = 2000


def require_rerun() -> ModuleType:
    """The ``rerun`` module, or a one-line error that says what to install."""
    try:
        import rerun
    except ImportError:
        raise ConfigError(
            "recording needs rerun-sdk: pip install 'nidtools[viz]' (or pip install rerun-sdk)"
        ) from None
    return rerun


class SlamRecording:
    """A rerun recording (``.rrd``) of one run, logged frame by frame.

    Args:
        path: the ``.rrd`` to write (atomically: complete or absent).
        camera: the frames' camera.
        cfg: ``viz`` settings.
        application: the recording's application id (what the viewer shows).
    """

    def __init__(
        self, path: Path, camera: PinholeCamera, cfg: VizConfig, application: str = "nid slam"
    ):
        self.rr = rr = require_rerun()
        self.cfg = cfg
        self.scale = float(min(max(cfg.image_scale, 0.05), 1.0))
        self.size = (
            max(round(camera.width * self.scale), 1),
            max(round(camera.height * self.scale), 1),
        )
        self._file = AtomicFile(Path(path))
        self.rec = rr.RecordingStream(application_id=application)
        self.rec.save(str(self._file.tmp_path))
        self._path: list[np.ndarray] = []
        sx, sy = self.size[0] / camera.width, self.size[1] / camera.height
        self.rec.log(
            IMAGE,
            rr.Pinhole(
                resolution=list(self.size),
                focal_length=[camera.fx * sx, camera.fy * sy],
                principal_point=[(camera.cx + 0.5) * sx - 0.5, (camera.cy + 0.5) * sy - 0.5],
                camera_xyz=rr.ViewCoordinates.RDF,
            ),
            static=True,
        )
        self.rec.log(
            f"{IMAGE}/mask",
            rr.AnnotationContext(
                [
                    (0, "static", (0, 0, 0, 0)),
                    (SEGMENTER, "segmenter", (230, 60, 60, 160)),
                    (MOTION, "motion", (60, 110, 240, 160)),
                ]
            ),
            static=True,
        )
        self.set_output_frame(np.eye(4))

    # ------------------------------------------------------------------ per frame
    def set_output_frame(self, T_out_world: np.ndarray) -> None:
        """Where slam's world lies in traj.txt's frame (changes once, when anchored)."""
        self.rec.log("world/slam", self._transform(T_out_world), static=True)

    def frame(
        self,
        index: int,
        T_world_cam: np.ndarray,
        color_rgb: np.ndarray,
        depth_m: np.ndarray,
        segmenter: np.ndarray | None = None,
        motion: np.ndarray | None = None,
        inpainted_rgb: np.ndarray | None = None,
    ) -> None:
        """Log one tracked frame: pose, path, images and the dynamic mask.

        Args:
            T_world_cam: (4, 4) camera-to-world in slam's world.
            color_rgb: (H, W, 3) uint8; depth_m: (H, W) metres, 0 invalid.
            segmenter, motion: (H, W) bool, the segmenter's mask and what only the motion
                masks found (None: nothing).
            inpainted_rgb: the repaired frame, where slam repaired one.
        """
        rr = self.rr
        self.rec.set_time("frame", sequence=int(index))
        self.rec.log(CAMERA, self._transform(T_world_cam))
        self._path.append(np.asarray(T_world_cam, np.float64)[:3, 3].astype(np.float32))
        path = np.asarray(self._path)
        if len(path) > MAX_PATH_POINTS:  # keep the file linear in the frames
            path = path[np.linspace(0, len(path) - 1, MAX_PATH_POINTS).astype(int)]
        self.rec.log("world/slam/path", rr.LineStrips3D([path], colors=[(250, 200, 40)]))
        self.rec.log(
            f"{IMAGE}/rgb", rr.Image(self._resize(color_rgb)).compress(self.cfg.jpeg_quality)
        )
        depth_mm = np.clip(np.nan_to_num(self._resize(depth_m, nearest=True)) * 1000, 0, 65535)
        self.rec.log(f"{IMAGE}/depth", rr.DepthImage(depth_mm.astype(np.uint16), meter=1000.0))
        labels = np.zeros(depth_m.shape, np.uint8)
        if segmenter is not None:
            labels[segmenter] = SEGMENTER
        if motion is not None:
            labels[motion & (labels == 0)] = MOTION
        self.rec.log(f"{IMAGE}/mask", rr.SegmentationImage(self._resize(labels, nearest=True)))
        if inpainted_rgb is not None:
            image = rr.Image(self._resize(inpainted_rgb)).compress(self.cfg.jpeg_quality)
            self.rec.log(f"{IMAGE}/inpainted", image)

    def keyframes(self, T_world_kf: list[np.ndarray]) -> None:
        """The keyframes' centres (their current, refined poses), at the current frame."""
        centres = np.asarray([T[:3, 3] for T in T_world_kf], np.float32).reshape(-1, 3)
        self.rec.log(
            "world/slam/keyframes", self.rr.Points3D(centres, radii=0.02, colors=[(80, 220, 120)])
        )

    def map_points(self, points_world: np.ndarray, colors_rgb: np.ndarray) -> None:
        """(N, 3) map points in slam's world with (N, 3) uint8 colours."""
        if len(points_world) > self.cfg.map_points:
            keep = np.linspace(0, len(points_world) - 1, self.cfg.map_points).astype(int)
            points_world, colors_rgb = points_world[keep], colors_rgb[keep]
        self.rec.log(
            "world/slam/map",
            self.rr.Points3D(points_world.astype(np.float32), colors=colors_rgb, radii=0.005),
        )

    def mesh(self, vertices: np.ndarray, faces: np.ndarray, colors_rgb: np.ndarray | None) -> None:
        """The extracted mesh (traj.txt's frame), once, outside the timeline."""
        self.rec.log(
            "world/mesh",
            self.rr.Mesh3D(
                vertex_positions=np.asarray(vertices, np.float32),
                triangle_indices=np.asarray(faces, np.uint32),
                vertex_colors=None if colors_rgb is None else np.asarray(colors_rgb)[:, :3],
            ),
            static=True,
        )

    # ------------------------------------------------------------------ the file
    def close(self, commit: bool = True) -> None:
        """Flush and rename the file into place (``commit``), or remove it."""
        self.rec.flush()
        self.rec.disconnect()
        if commit:
            self._file.commit()
        else:
            self._file.discard()

    def _transform(self, T: np.ndarray):
        T = np.asarray(T, np.float64)
        return self.rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])

    def _resize(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        if self.scale == 1.0:
            return image
        interp = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
        return cv2.resize(image, self.size, interpolation=interp)


def keyframe_points(
    keyframes, camera: PinholeCamera, step: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) world points and (N, 3) colours of every ``step``-th valid static pixel
    of ``keyframes`` (objects with ``depth_m``, ``color_rgb``, ``T_world_cam``)."""
    pts, cols = [], []
    for kf in keyframes:
        d = kf.depth_m[::step, ::step]
        v, u = np.nonzero(d > 0)
        if v.size == 0:
            continue
        p = camera.backproject(u * step, v * step, d[v, u].astype(np.float64))
        T = np.asarray(kf.T_world_cam, np.float64)
        pts.append(p @ T[:3, :3].T + T[:3, 3])
        cols.append(kf.color_rgb[::step, ::step][v, u])
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
    return np.concatenate(pts), np.concatenate(cols)
