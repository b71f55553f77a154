"""``nid synth``: render a dynamic RGB-D sequence in the TUM layout, with its ground truth.

Output folder::

    rgb.txt, depth.txt, groundtruth.txt   TUM RGB-D layout (so every reader works unchanged)
    rgb/*.png, depth/*.png                the sensor's frames (16-bit depth, 5000 per metre)
    intrinsics.yaml                       the camera (read by the TUM reader)
    masks/*.png                           255 where an actor is the nearest surface, else 0
    masks_people/*.png                    the same for people only (with --objects): what a
                                          person-only segmenter could find
    static/rgb/*.png, static/depth/*.png  the same views without actors, exact depth
    actors.txt                            per frame and actor: timestamp id x y z height radius
                                          kind (person, or object: a pushed box)
    mesh.ply                              the static scene (cells of ~5 cm)
    mesh_seen.ply                         its cells seen by the camera within the sensor range
    synth.yaml                            the resolved config that made all this
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from nidtools.artifacts.base import atomic_output
from nidtools.artifacts.lock import output_lock
from nidtools.camera import PinholeCamera, kinect_focal_px
from nidtools.config import Config, SynthConfig, config_to_yaml
from nidtools.errors import ArtifactError, ConfigError
from nidtools.progress import Progress
from nidtools.synth.mesh import SeenCells, scene_mesh
from nidtools.synth.render import Renderer
from nidtools.synth.scene import build_scene, camera_path
from nidtools.synth.sensor import exact_depth, exposure_gains, kinect_depth, noisy_color
from nidtools.threads import helper_pool, resolve_threads
from nidtools.trajectory import Trajectory, write_tum_trajectory

DEPTH_SCALE = 5000.0


@dataclass
class SynthSummary:
    out_dir: Path
    frames: int
    seconds: float
    dynamic_share_mean: float
    dynamic_share_max: float
    frames_over_20pct: int
    mesh_seen_share: float

    def lines(self) -> list[str]:
        return [
            f"wrote {self.frames} frames to {self.out_dir} in {self.seconds:.1f} s "
            f"({self.frames / max(self.seconds, 1e-9):.1f} frames/s)",
            f"actors cover {100 * self.dynamic_share_mean:.1f}% of a frame on average, "
            f"{100 * self.dynamic_share_max:.1f}% at most; "
            f"{self.frames_over_20pct} frames over 20%",
            f"ground truth: groundtruth.txt, masks/, static/, mesh.ply, mesh_seen.ply "
            f"({100 * self.mesh_seen_share:.0f}% of the scene's surface seen)",
        ]


def synth_camera(cfg: SynthConfig) -> PinholeCamera:
    f = cfg.focal_px if cfg.focal_px is not None else kinect_focal_px(cfg.width)
    return PinholeCamera(cfg.width, cfg.height, f, f, (cfg.width - 1) / 2, (cfg.height - 1) / 2)


def _check(cfg: SynthConfig) -> None:
    """What no single value's range says (those the config checks where it is read)."""
    if cfg.camera_motion == "loop" and (cfg.actors > 0 or cfg.objects > 0):
        # The loop crosses the actors' walking lines: the eye would pass through them.
        raise ConfigError(
            "synth.camera_motion 'loop' passes where the actors walk: use --actors 0 "
            "--objects 0 (as the synth-loop preset does)"
        )


def _png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
        raise ArtifactError(f"cannot write {path}")


class _PngWriter:
    """Encodes PNGs on worker threads (OpenCV releases the GIL), overlapping rendering
    (``workers`` 0: in the caller).

    At most ``max_pending`` images wait, so memory stays bounded; a failed write is
    raised on the next call or on close.
    """

    def __init__(self, workers: int = 2, max_pending: int = 12):
        self._pool = helper_pool(workers, "nid-png")
        self._pending: deque = deque()
        self._max = max_pending

    def write(self, path: Path, image: np.ndarray) -> None:
        self._pending.append(self._pool.submit(_png, path, image))
        while len(self._pending) > self._max:
            self._pending.popleft().result()

    def close(self) -> None:
        try:
            while self._pending:
                self._pending.popleft().result()
        finally:
            self._pool.shutdown(cancel_futures=True)


def _to_u8(color: np.ndarray) -> np.ndarray:
    return (np.clip(color, 0, 1) * 255 + 0.5).astype(np.uint8)[:, :, ::-1]  # RGB -> BGR


def _to_u16(depth_m: np.ndarray) -> np.ndarray:
    return np.clip(np.round(depth_m * DEPTH_SCALE), 0, 65535).astype(np.uint16)


def run_synth(
    out_dir: Path, config: Config, progress: bool = True, threads: int = 0
) -> SynthSummary:
    """Render the sequence ``config.synth`` describes into ``out_dir``.

    The text files (``rgb.txt``, ``groundtruth.txt``, ...) are written last and
    atomically, so an interrupted run never looks like a complete dataset.

    Args:
        threads: CPU threads in all (0: what the process may use): rendering on this
            one, PNGs encoded on up to two more (none at one thread).
    """
    with output_lock(Path(out_dir), "nid synth"):
        return _run_synth(out_dir, config, progress, resolve_threads(threads))


def _run_synth(out_dir: Path, config: Config, progress: bool, threads: int) -> SynthSummary:

    cfg = config.synth
    _check(cfg)
    t0 = time.perf_counter()
    out = Path(out_dir)
    try:
        subs = ["rgb", "depth", "masks", "static/rgb", "static/depth"]
        for sub in subs + (["masks_people"] if cfg.objects else []):
            (out / sub).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArtifactError(f"cannot write to {out}: {exc.strerror or exc}") from None
    scene = build_scene(cfg)
    camera = synth_camera(cfg)
    renderer = Renderer(scene, camera)
    times = np.arange(cfg.frames) / cfg.fps
    poses = camera_path(cfg, times)
    seen = SeenCells(scene, cfg.mesh_cell_m)
    rng = np.random.default_rng([cfg.seed, 2])
    gains = exposure_gains(times, cfg.exposure, np.random.default_rng([cfg.seed, 3]))
    rgb_lines, depth_lines, actor_lines, shares = [], [], [], []
    png = _PngWriter(workers=min(2, threads - 1))
    bar = Progress(cfg.frames, "synth", "frame", enabled=progress)
    try:
        for t, T, gain in zip(times, poses, gains, strict=True):
            view = renderer.render(T, float(t))
            if gain != 1:  # the camera's exposure (the static views' too), before its noise
                view.color = np.clip(view.color * gain, 0, 1)
                view.static_color = np.clip(view.static_color * gain, 0, 1)
            name = f"{t:.6f}"
            if cfg.noise:
                depth = kinect_depth(
                    view.depth_m, view.cos_incidence, rng, cfg.min_range_m, cfg.max_range_m
                )
                color = noisy_color(view.color, rng)
            else:
                depth = exact_depth(view.depth_m, cfg.min_range_m, cfg.max_range_m)
                color = view.color
            static_depth = exact_depth(view.static_depth_m)
            png.write(out / "rgb" / f"{name}.png", _to_u8(color))
            png.write(out / "depth" / f"{name}.png", _to_u16(depth))
            png.write(out / "masks" / f"{name}.png", view.dynamic_mask.astype(np.uint8) * 255)
            if cfg.objects:
                png.write(
                    out / "masks_people" / f"{name}.png", view.people_mask.astype(np.uint8) * 255
                )
            png.write(out / "static" / "rgb" / f"{name}.png", _to_u8(view.static_color))
            png.write(out / "static" / "depth" / f"{name}.png", _to_u16(static_depth))
            in_range = (static_depth >= cfg.min_range_m) & (static_depth <= cfg.max_range_m)
            seen.add(view.static_box, view.static_face, view.static_uv, in_range)
            rgb_lines.append(f"{name} rgb/{name}.png")
            depth_lines.append(f"{name} depth/{name}.png")
            for k, actor in enumerate(scene.actors):
                p = actor.position(float(t))
                actor_lines.append(
                    f"{name} {k} {p[0]:.5f} {p[1]:.5f} {p[2]:.5f} "
                    f"{actor.height_m:.4f} {actor.radius_m:.4f} {actor.kind}"
                )
            shares.append(float(view.dynamic_mask.mean()))
            bar.update()
        png.close()
    finally:
        bar.close()
        png.close()

    scene_mesh(scene, cfg.mesh_cell_m).export(out / "mesh.ply")
    scene_mesh(scene, cfg.mesh_cell_m, seen).export(out / "mesh_seen.ply")
    f = camera
    with atomic_output(out / "intrinsics.yaml") as tmp:
        tmp.write_text(
            f"# pinhole camera of this synthetic sequence (OpenCV convention)\n"
            f"fx: {f.fx}\nfy: {f.fy}\ncx: {f.cx}\ncy: {f.cy}\n"
            f"width: {f.width}\nheight: {f.height}\ndepth_scale: {DEPTH_SCALE}\nfps: {cfg.fps}\n"
        )
    with atomic_output(out / "synth.yaml") as tmp:
        tmp.write_text("# resolved config of `nid synth`\n" + config_to_yaml(config))
    with atomic_output(out / "actors.txt") as tmp:
        tmp.write_text(
            "# timestamp actor_id x y z_floor height_m radius_m kind (world, metres; kind: "
            "person or object)\n" + "".join(line + "\n" for line in actor_lines)
        )
    write_tum_trajectory(
        out / "groundtruth.txt",
        Trajectory(times, poses),
        header="ground truth of nid synth: camera-to-world, world z up",
    )
    for list_name, lines, kind in (
        ("depth.txt", depth_lines, "depth maps"),
        ("rgb.txt", rgb_lines, "color images"),
    ):
        with atomic_output(out / list_name) as tmp:
            tmp.write_text(f"# {kind}\n# timestamp filename\n" + "".join(ln + "\n" for ln in lines))
    shares_arr = np.asarray(shares, dtype=np.float64)
    return SynthSummary(
        out_dir=out,
        frames=cfg.frames,
        seconds=time.perf_counter() - t0,
        dynamic_share_mean=float(shares_arr.mean()),
        dynamic_share_max=float(np.max(shares_arr)),
        frames_over_20pct=int((shares_arr > 0.2).sum()),
        mesh_seen_share=seen.share_seen(),
    )
