"""``nid view RUN_DIR``: the recording of a finished run, built from its artifacts.

For runs made without ``nid slam --record``: the poses and keyframes come from
``ckpt.pt`` (its final, graph-optimised estimate; ``traj.txt`` when there is no
checkpoint), the images from ``frames.h5``, the masks from ``masks.h5`` (else the
segmenter's masks in ``frames.h5``), the repaired frames from ``inpainted.h5`` and the
mesh from ``mesh.ply``, whichever of those the run folder has. The layout is that of
:mod:`nidtools.viz.recording`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nidtools.config import VizConfig
from nidtools.errors import ArtifactError
from nidtools.progress import Progress
from nidtools.slam.graph.keyframes import Keyframe


@dataclass
class ViewSummary:
    path: Path
    frames: int
    keyframes: int
    sources: list[str]

    def lines(self) -> list[str]:
        return [
            f"wrote {self.path}: {self.frames} frames, {self.keyframes} keyframes "
            f"(from {', '.join(self.sources)})",
            f"open it with: rerun {self.path}",
        ]


def build_recording(
    run_dir: Path,
    out_path: Path,
    cfg: VizConfig,
    frames_path: Path | None = None,
    progress: bool = True,
) -> ViewSummary:
    """Write the rerun recording of the run in ``run_dir`` to ``out_path``.

    Raises:
        ArtifactError: no frames.h5 to take the images from, no poses (neither
            ckpt.pt nor traj.txt), or unreadable artifacts.
        ConfigError: rerun-sdk is not installed.
    """
    from nidtools.artifacts.frames import FramesReader
    from nidtools.artifacts.masks import MOTION, SEGMENTER
    from nidtools.viz.recording import SlamRecording, keyframe_points, require_rerun

    require_rerun()
    run = Path(run_dir)
    if not run.is_dir():
        raise ArtifactError(f"{run} is not a run folder")
    sources: list[str] = []
    T_out_world = np.eye(4)
    poses: dict[int, np.ndarray] = {}
    keyframes: list[Keyframe] = []
    ckpt = None
    ckpt_frames = None
    if (run / "ckpt.pt").is_file():
        from nidtools.slam.run.checkpoint import SlamCheckpoint

        ckpt = SlamCheckpoint(run / "ckpt.pt")
        poses = ckpt.poses()
        T_out_world = ckpt.T_out_world
        ckpt_frames = ckpt.frames_path()
        sources.append("ckpt.pt")
    frames_path = _frames_path(run, frames_path, ckpt_frames)
    sources.append(str(frames_path))
    with FramesReader(frames_path) as reader:
        if ckpt is not None:  # its keyframes' pixels are the frames file's
            keyframes = ckpt.keyframes(reader)
        if not poses:
            poses = _poses_from_trajectory(run / "traj.txt", reader.timestamps_s)
            sources.append("traj.txt")
        masks = _masks(run / "masks.h5")
        if masks:
            sources.append("masks.h5")
        inpainted = _Inpainted(run / "inpainted.h5") if (run / "inpainted.h5").is_file() else None
        if inpainted is not None:
            sources.append("inpainted.h5")
        rec = SlamRecording(Path(out_path), reader.camera, cfg, application="nid view")
        try:
            rec.set_output_frame(T_out_world)
            kf_frames = {k.frame: n for n, k in enumerate(keyframes)}
            bar = Progress(len(poses), "view", "frame", enabled=progress)
            for count, i in enumerate(sorted(poses), start=1):
                frame = reader[i]
                codes = masks.get(i)
                if codes is not None:
                    seg, motion = codes == SEGMENTER, codes == MOTION
                else:
                    seg, motion = frame.mask, None
                rep = inpainted.get(frame.timestamp_s) if inpainted is not None else None
                rec.frame(i, poses[i], frame.color_rgb, frame.depth_m, seg, motion, rep)
                if i in kf_frames:
                    rec.keyframes([k.T_world_cam for k in keyframes[: kf_frames[i] + 1]])
                if count % max(cfg.map_every, 1) == 0 or count == len(poses):
                    seen = [k for k in keyframes if k.frame <= i]
                    rec.map_points(*keyframe_points(seen, reader.camera))
                bar.update()
            bar.close()
            if (run / "mesh.ply").is_file():
                from nidtools.artifacts.mesh_file import read_mesh

                mesh = read_mesh(run / "mesh.ply")
                colors = getattr(mesh.visual, "vertex_colors", None)
                rec.mesh(mesh.vertices, mesh.faces, colors)
                sources.append("mesh.ply")
        except BaseException:
            rec.close(commit=False)
            raise
        finally:
            if inpainted is not None:
                inpainted.close()
        rec.close(commit=True)
    return ViewSummary(Path(out_path), len(poses), len(keyframes), sources)


def _frames_path(run: Path, given: Path | None, from_ckpt: Path | None) -> Path:
    for candidate in (given, run / "frames.h5", from_ckpt):
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    if given is not None:
        raise ArtifactError(f"{given} does not exist")
    raise ArtifactError(
        f"no frames.h5 for {run} (not in the folder, nor where ckpt.pt says); give --frames-file"
    )


def _poses_from_trajectory(path: Path, timestamps_s: np.ndarray) -> dict[int, np.ndarray]:
    """Frame index -> pose of ``traj.txt`` (its lines matched to the frames by timestamp,
    within 1 ms)."""
    from nidtools.association import associate_greedy
    from nidtools.trajectory import read_tum_trajectory

    if not path.is_file():
        raise ArtifactError(f"{path.parent} has neither ckpt.pt nor traj.txt: no poses to show")
    traj = read_tum_trajectory(path)
    idx_frame, idx_line = associate_greedy(timestamps_s, traj.timestamps_s, 1e-3)
    return {int(i): traj.T_world_cam[j] for i, j in zip(idx_frame, idx_line, strict=True)}


def _masks(path: Path) -> dict[int, np.ndarray]:
    if not path.is_file():
        return {}
    from nidtools.artifacts.masks import read_masks

    frames, codes = read_masks(path)
    return {int(f): c for f, c in zip(frames, codes, strict=True)}


class _Inpainted:
    """The repaired colour images of ``inpainted.h5``, by timestamp, read as needed."""

    def __init__(self, path: Path):
        from nidtools.artifacts.frames import FramesReader

        self.reader = FramesReader(path)
        self.index = {round(float(t), 6): i for i, t in enumerate(self.reader.timestamps_s)}

    def get(self, timestamp_s: float) -> np.ndarray | None:
        i = self.index.get(round(float(timestamp_s), 6))
        return None if i is None else self.reader[i].color_rgb

    def close(self) -> None:
        self.reader.close()
