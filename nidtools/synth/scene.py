"""The synthetic world: a furnished room, walking people and the camera's path.

World frame: z up, the floor at z = 0, metres. The room spans
x in [-2.8, 2.8], y in [-2.4, 2.4], z in [0, 2.7]; the camera starts near x = -2
looking along +x at a table, and the people walk across its view along lines
parallel to y. The furniture stands in the half x > 0.28; the camera moves in the
free half (hand-held sway, fast turns in place, or a closed loop: see
:func:`camera_path`). Everything random is drawn from one ``numpy`` generator seeded by
``SynthConfig.seed``, so a seed gives the same sequence on every machine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nidtools.config import SynthConfig
from nidtools.synth.primitives import Box, Capsule, Sphere
from nidtools.synth.textures import Texture, make_texture

ROOM_MIN = np.array([-2.8, -2.4, 0.0])
ROOM_MAX = np.array([2.8, 2.4, 2.7])
CAMERA_START = np.array([-2.0, 0.0, 1.45])
LOOK_AT = np.array([1.2, 0.0, 0.75])


def _shuttle_position(
    start: np.ndarray, end: np.ndarray, speed_mps: float, phase: float, t_s: float
) -> np.ndarray:
    """(3,) point at time ``t_s`` on a back-and-forth walk between ``start`` and ``end``."""
    length = float(np.linalg.norm(end - start))
    if length < 1e-9 or speed_mps <= 0:
        return start.copy()
    # s goes 0 -> 1 -> 0 ...; the mean speed along the line is speed_mps.
    s = 0.5 - 0.5 * np.cos(np.pi * (speed_mps * t_s / length + phase))
    return start + s * (end - start)


@dataclass
class Actor:
    """A person walking back and forth between ``start`` and ``end`` (floor points).

    The speed profile is smooth (cosine ease at the turning points), so the path has
    no velocity jumps.
    """

    start: np.ndarray
    end: np.ndarray
    speed_mps: float
    height_m: float
    radius_m: float
    phase: float
    texture: int
    head_texture: int
    kind: str = "person"

    def position(self, t_s: float) -> np.ndarray:
        """(3,) floor point under the actor at time ``t_s``."""
        return _shuttle_position(self.start, self.end, self.speed_mps, self.phase, t_s)

    def shapes(self, t_s: float) -> list[Capsule | Sphere]:
        """Body capsule and head sphere at time ``t_s``."""
        p = self.position(t_s)
        r, h = self.radius_m, self.height_m
        head_r = 0.065 * h
        body_top = h - 2 * head_r - 0.03  # a small neck gap
        a = p + [0, 0, r + 0.02]
        b = p + [0, 0, max(body_top - r, r + 0.03)]
        return [
            Capsule(a, b, r, texture=self.texture),
            Sphere(p + [0, 0, h - head_r], head_r, texture=self.head_texture),
        ]


@dataclass
class PushedBox:
    """A box pushed back and forth along the floor between ``start`` and ``end``, with the
    same smooth speed profile as :class:`Actor`: a mover that is not a person."""

    start: np.ndarray
    end: np.ndarray
    speed_mps: float
    half: np.ndarray  # (3,) half extents, metres
    yaw: float
    phase: float
    texture: int
    kind: str = "object"

    def position(self, t_s: float) -> np.ndarray:
        """(3,) floor point under the box's centre at time ``t_s``."""
        return _shuttle_position(self.start, self.end, self.speed_mps, self.phase, t_s)

    @property
    def height_m(self) -> float:
        return float(2 * self.half[2])

    @property
    def radius_m(self) -> float:
        return float(np.linalg.norm(self.half[:2]))

    def shapes(self, t_s: float) -> list[Box]:
        return [Box(self.position(t_s) + [0, 0, self.half[2]], self.half, self.yaw, self.texture)]


@dataclass
class Scene:
    boxes: list[Box]  # boxes[0] is the room (rays hit it from inside)
    textures: list[Texture]
    actors: list[Actor | PushedBox]  # people first, then objects
    room_face_textures: tuple[int, ...]  # per room face (2 * axis + side)


def _look_at(eye: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """(4, 4) T_world_cam with OpenCV axes (x right, y down, z forward), world z up."""
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    c, s = np.cos(roll), np.sin(roll)
    r, d = c * r + s * d, -s * r + c * d  # roll about the viewing axis
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, d, f, eye
    return T


def camera_path(cfg: SynthConfig, times_s: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_world_cam (camera-to-world, OpenCV axes, world z up) at ``times_s`` (s).

    ``cfg.camera_motion`` picks the path; every random phase comes from ``cfg.seed``:

    * ``handheld``: the eye and the point looked at each follow a sum of slow sinusoids
      with random phases around ``CAMERA_START`` and ``LOOK_AT``; a slight roll
      oscillates on top. ``camera_speed`` scales the frequencies.
    * ``rotation`` (like TUM fr1/rpy): the eye jitters by a few cm around
      ``CAMERA_START`` while the view turns fast about all three axes around the
      direction towards ``LOOK_AT`` (see :func:`_rotation_path`). ``camera_speed``
      scales the frequencies.
    * ``loop``: one lap of a 6.7 m ellipse in the free half of the room, looking at the
      table side and sweeping +-56 deg of yaw (see :func:`_loop_path`). The lap lasts
      ``frames / fps``, so the pose at that time equals the pose at time 0;
      ``camera_speed`` is unused.
    """
    times = np.asarray(times_s, dtype=np.float64)
    if cfg.camera_motion == "handheld":
        return _handheld_path(cfg, times)
    if cfg.camera_motion == "rotation":
        return _rotation_path(cfg, times)
    if cfg.camera_motion == "loop":
        return _loop_path(cfg, times)
    raise ValueError(f"unknown camera_motion {cfg.camera_motion!r}")


def _handheld_path(cfg: SynthConfig, times_s: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_world_cam of the smooth hand-held path (``camera_motion: handheld``)."""
    rng = np.random.default_rng([cfg.seed, 1])
    phases = rng.uniform(0, 2 * np.pi, 8)
    w = 2 * np.pi * cfg.camera_speed * np.array([0.13, 0.17, 0.11, 0.19, 0.23, 0.15, 0.21, 0.09])
    amp = cfg.camera_amplitude_m
    poses = []
    for t in np.asarray(times_s, dtype=np.float64):
        eye = CAMERA_START + amp * np.array(
            [
                0.8 * np.sin(w[0] * t + phases[0]),
                np.sin(w[1] * t + phases[1]),
                0.4 * np.sin(w[2] * t + phases[2]),
            ]
        )
        target = LOOK_AT + 1.6 * amp * np.array(
            [
                0.3 * np.sin(w[3] * t + phases[3]),
                np.sin(w[4] * t + phases[4]),
                0.5 * np.sin(w[5] * t + phases[5]),
            ]
        )
        roll = np.deg2rad(6.0) * np.sin(w[6] * t + phases[6])
        poses.append(_look_at(eye, target, roll))
    return np.stack(poses)


#: ``rotation``: per angle, (amplitude deg, frequency Hz at camera_speed 1, shaken) of
#: each sinusoid. The amplitudes of an angle sum to its bound (yaw 35, pitch 21, roll
#: 26 deg); the fast "shaken" terms are scaled by a common burst envelope, so the
#: angular speed comes in bursts (mean ~50 deg/s, peaks ~120-170 deg/s) as in fr1/rpy.
_ROTATION_TERMS: dict[str, tuple[tuple[float, float, bool], ...]] = {
    "yaw": ((21.0, 0.19, False), (6.0, 0.43, False), (8.0, 1.7, True)),
    "pitch": ((12.0, 0.23, False), (4.0, 0.51, False), (5.0, 1.9, True)),
    "roll": ((14.0, 0.15, False), (4.0, 0.39, False), (8.0, 1.5, True)),
}
_ROTATION_BURST_HZ = 0.3
"""Bursts of shaking per second (the envelope sin^2(pi f t + phase))."""
_ROTATION_JITTER_M = np.array([0.04, 0.04, 0.03])
_ROTATION_JITTER_HZ = np.array([0.31, 0.37, 0.43])


def _rotation_path(cfg: SynthConfig, times_s: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_world_cam of fast turns in place (``camera_motion: rotation``).

    Yaw (about world z), pitch (elevation) and roll (about the viewing axis) are offsets
    from the direction ``CAMERA_START`` -> ``LOOK_AT`` (12 deg down), each a sum of the
    sinusoids in ``_ROTATION_TERMS`` with random phases; the eye moves by at most
    ``_ROTATION_JITTER_M`` (3-4 cm) about ``CAMERA_START``. The view stays between 33
    deg down and 9 deg up (never at the ceiling alone), on the furnished half of the
    room; where it turns towards a far corner (5.2-5.5 m), up to ~10% of the image lies
    past the sensor's 5 m (typically 3-5%).

    Angular speed at ``camera_speed`` 1, over 200 frames at 30 fps: mean 51-58 deg/s,
    peak 120-166 deg/s depending on the seed (fr1/rpy: mean 50, peak ~190).
    """
    rng = np.random.default_rng([cfg.seed, 3])
    speed = cfg.camera_speed
    phases = {k: rng.uniform(0, 2 * np.pi, len(v)) for k, v in _ROTATION_TERMS.items()}
    burst_phase = rng.uniform(0, np.pi)
    jitter_phases = rng.uniform(0, 2 * np.pi, 3)
    base = LOOK_AT - CAMERA_START
    yaw0 = np.arctan2(base[1], base[0])
    pitch0 = np.arctan2(base[2], np.hypot(base[0], base[1]))
    poses = []
    for t in times_s:
        burst = np.sin(np.pi * _ROTATION_BURST_HZ * speed * t + burst_phase) ** 2
        angle = {
            k: np.deg2rad(
                sum(
                    a * np.sin(2 * np.pi * f * speed * t + p) * (burst if shaken else 1.0)
                    for (a, f, shaken), p in zip(terms, phases[k], strict=True)
                )
            )
            for k, terms in _ROTATION_TERMS.items()
        }
        yaw, pitch = yaw0 + angle["yaw"], pitch0 + angle["pitch"]
        eye = CAMERA_START + _ROTATION_JITTER_M * np.sin(
            2 * np.pi * _ROTATION_JITTER_HZ * speed * t + jitter_phases
        )
        forward = np.array(
            [np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)]
        )
        poses.append(_look_at(eye, eye + forward, angle["roll"]))
    return np.stack(poses)


#: ``loop``: the eye's ellipse (centre x, y and semi-axes along x, y; metres) in the
#: room's free half (x < 0; the furniture stands at x > 0.28), 0.8-1.1 m from the walls.
#: Its left end is ``CAMERA_START``; it is 6.69 m long.
LOOP_CENTER = np.array([-1.2, 0.0])
LOOP_SEMI_AXES = np.array([0.8, 1.3])
LOOP_HEIGHT_M = 1.45
#: ``loop``: the point looked at is (x, -LOOP_TARGET_Y_GAIN * eye y, z) plus a small
#: wobble: on the table and the floor in front of it, on the side opposite the eye, so
#: the view sweeps the furniture (+-56 deg of yaw) and stays within the sensor's range.
LOOP_TARGET_XZ = np.array([1.0, 0.6])
LOOP_TARGET_Y_GAIN = 1.5


def _loop_angle(u: np.ndarray) -> np.ndarray:
    """Ellipse angle (rad) at lap fraction ``u`` in [0, 1]: equal steps of ``u`` are
    equal steps along the ellipse (constant speed), starting at angle pi (the eye at
    ``CAMERA_START``) and going counter-clockwise seen from above."""
    grid = np.linspace(np.pi, 3 * np.pi, 4097)
    a, b = LOOP_SEMI_AXES
    ds = np.hypot(a * np.sin(grid), b * np.cos(grid))
    s = np.concatenate([[0.0], np.cumsum((ds[1:] + ds[:-1]) / 2)])
    return np.interp(u, s / s[-1], grid)


def _loop_path(cfg: SynthConfig, times_s: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_world_cam of one closed lap (``camera_motion: loop``).

    The eye goes once around the ellipse ``LOOP_CENTER``/``LOOP_SEMI_AXES`` at constant
    horizontal speed in ``frames / fps`` seconds (600 frames at 30 fps: 0.33 m/s),
    starting at ``CAMERA_START``'s x, y, its height varying smoothly by +-8 cm about
    ``LOOP_HEIGHT_M``. It looks at the table side of the room (see ``LOOP_TARGET_XZ``),
    the target wobbling by 10-20 cm and the roll by +-3 deg, all with random phases:
    the eye stays 0.8 m or more from every wall and piece of furniture, the view sees
    10-30% furniture and over 90% of its pixels have depth within 0.4-5 m.
    Every term is periodic in the lap fraction ``u = t / (frames / fps)`` taken modulo
    1, so the pose at ``t = frames / fps`` is exactly the pose at 0.
    """
    rng = np.random.default_rng([cfg.seed, 4])
    ph = rng.uniform(0, 2 * np.pi, 4)
    u = np.mod(times_s / (cfg.frames / cfg.fps), 1.0)
    phi = _loop_angle(u)
    w = 2 * np.pi * u
    eyes = np.stack(
        [
            LOOP_CENTER[0] + LOOP_SEMI_AXES[0] * np.cos(phi),
            LOOP_CENTER[1] + LOOP_SEMI_AXES[1] * np.sin(phi),
            LOOP_HEIGHT_M + 0.08 * np.sin(2 * w + ph[0]),
        ],
        axis=1,
    )
    targets = np.stack(
        [
            np.full_like(u, LOOP_TARGET_XZ[0]),
            -LOOP_TARGET_Y_GAIN * eyes[:, 1] + 0.2 * np.sin(3 * w + ph[1]),
            LOOP_TARGET_XZ[1] + 0.1 * np.sin(2 * w + ph[2]),
        ],
        axis=1,
    )
    rolls = np.deg2rad(3.0) * np.sin(4 * w + ph[3])
    return np.stack([_look_at(e, g, r) for e, g, r in zip(eyes, targets, rolls, strict=True)])


def build_scene(cfg: SynthConfig) -> Scene:
    """The room, its furniture and the actors for ``cfg`` (deterministic in ``cfg.seed``)."""
    rng = np.random.default_rng([cfg.seed, 0])
    textures: list[Texture] = []

    def tex(kind: str, period: float) -> int:
        textures.append(make_texture(rng, kind, 512, period))
        return len(textures) - 1

    floor = tex("floor", 2.4)
    ceiling = tex("wall", 3.0)
    walls = [tex("wall", 3.0) for _ in range(4)]
    # Room faces: 2*axis + side; axis 0 = x walls, 1 = y walls, 2 = floor/ceiling.
    room_faces = (walls[0], walls[1], walls[2], walls[3], floor, ceiling)
    room = Box((ROOM_MIN + ROOM_MAX) / 2, (ROOM_MAX - ROOM_MIN) / 2, inside=True, name="room")
    boxes = [room]

    wood = tex("wood", 1.0)
    yaw = rng.uniform(-0.15, 0.15)
    top_c = np.array([LOOK_AT[0], 0.0, 0.74])
    top_h = np.array([0.8, 0.45, 0.025])
    boxes.append(Box(top_c, top_h, yaw, wood, name="table top"))
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    for sx in (-1, 1):
        for sy in (-1, 1):
            xy = top_c[:2] + R @ (np.array([sx, sy]) * (top_h[:2] - 0.06))
            boxes.append(
                Box(
                    np.array([xy[0], xy[1], 0.3575]),
                    np.array([0.03, 0.03, 0.3575]),
                    yaw,
                    wood,
                    name="table leg",
                )
            )
    boxes.append(
        Box(
            np.array([2.5, -1.3, 0.55]),
            np.array([0.28, 0.6, 0.55]),
            0.0,
            tex("box", 1.0),
            name="cabinet",
        )
    )
    boxes.append(
        Box(
            np.array([1.4, 2.18, 0.9]),
            np.array([0.55, 0.2, 0.9]),
            0.0,
            tex("wood", 1.0),
            name="shelf",
        )
    )
    # Boxes on the floor, away from the table, the walking lines and the walls.
    placed = attempts = 0
    while placed < 3 and attempts < 1000:
        attempts += 1
        half = rng.uniform(0.12, 0.3, 3)
        c = np.array([rng.uniform(0.7, 2.4), rng.uniform(-1.9, 1.9), half[2]])
        if any(np.linalg.norm(c[:2] - b.center[:2]) < 0.75 for b in boxes[1:]):
            continue
        boxes.append(Box(c, half, rng.uniform(0, np.pi), tex("box", 0.8), name="box"))
        placed += 1
    half = np.array([0.15, 0.11, 0.09])
    boxes.append(
        Box(
            top_c + [0.2, 0.1, 0.025 + half[2]],
            half,
            rng.uniform(0, np.pi),
            tex("box", 0.5),
            name="box on table",
        )
    )

    actors: list[Actor | PushedBox] = []
    distances = cfg.actor_distance_m or [1.5]
    for k in range(cfg.actors):
        distance = distances[k % len(distances)]
        x = CAMERA_START[0] + distance
        # Walk a little past the edges of the view, so actors are in it most of the time.
        half_len = min(0.75 * distance + 0.5, 2.1)
        direction = 1 if k % 2 == 0 else -1
        actors.append(
            Actor(
                start=np.array([x, -half_len * direction, 0.0]),
                end=np.array([x, half_len * direction, 0.0]),
                speed_mps=cfg.actor_speed_mps * rng.uniform(0.85, 1.15),
                height_m=cfg.actor_height_m * rng.uniform(0.95, 1.05),
                radius_m=cfg.actor_radius_m,
                # Start where the actor is about to walk into the view (s ~ 0.25-0.4).
                phase=rng.uniform(0.25, 0.45) + k / cfg.actors,  # staggered: one is in view
                texture=tex("cloth", 0.6),
                head_texture=tex("cloth", 0.3),
            )
        )
    object_distances = cfg.object_distance_m or [1.75]
    for k in range(cfg.objects):
        x = CAMERA_START[0] + object_distances[k % len(object_distances)]
        half_len = min(0.75 * (x - CAMERA_START[0]) + 0.4, 2.0)
        direction = -1 if k % 2 == 0 else 1  # against the first person
        actors.append(
            PushedBox(
                start=np.array([x, -half_len * direction, 0.0]),
                end=np.array([x, half_len * direction, 0.0]),
                speed_mps=cfg.object_speed_mps * rng.uniform(0.85, 1.15),
                half=np.array([0.17, 0.24, 0.22]) * rng.uniform(0.9, 1.1, 3),
                yaw=float(rng.uniform(-0.2, 0.2)),
                phase=rng.uniform(0.3, 0.45) + k / max(cfg.objects, 1),
                texture=tex("box", 0.5),
            )
        )
    return Scene(boxes, textures, actors, room_faces)
