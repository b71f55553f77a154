"""The synthetic world: a furnished room, walking people and a hand-held camera path.

World frame: z up, the floor at z = 0, metres. The room spans
x in [-2.8, 2.8], y in [-2.4, 2.4], z in [0, 2.7]; the camera starts near x = -2
looking along +x at a table, and the people walk across its view along lines
parallel to y. Everything random is drawn from one ``numpy`` generator seeded by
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

    def position(self, t_s: float) -> np.ndarray:
        """(3,) floor point under the actor at time ``t_s``."""
        length = float(np.linalg.norm(self.end - self.start))
        if length < 1e-9 or self.speed_mps <= 0:
            return self.start.copy()
        # s goes 0 -> 1 -> 0 ...; the mean speed along the line is speed_mps.
        s = 0.5 - 0.5 * np.cos(np.pi * (self.speed_mps * t_s / length + self.phase))
        return self.start + s * (self.end - self.start)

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
class Scene:
    boxes: list[Box]  # boxes[0] is the room (rays hit it from inside)
    textures: list[Texture]
    actors: list[Actor]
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
    """(N, 4, 4) T_world_cam of a smooth hand-held path at the given times.

    The eye and the point looked at each follow a sum of slow sinusoids with random
    phases; a slight roll oscillates on top. ``camera_speed`` scales the frequencies.
    """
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
                Box([xy[0], xy[1], 0.3575], [0.03, 0.03, 0.3575], yaw, wood, name="table leg")
            )
    boxes.append(Box([2.5, -1.3, 0.55], [0.28, 0.6, 0.55], 0.0, tex("box", 1.0), name="cabinet"))
    boxes.append(Box([1.4, 2.18, 0.9], [0.55, 0.2, 0.9], 0.0, tex("wood", 1.0), name="shelf"))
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

    actors = []
    distances = cfg.actor_distance_m or [1.5]
    for k in range(cfg.actors):
        distance = distances[k % len(distances)]
        x = CAMERA_START[0] + distance
        # Walk a little past the edges of the view, so actors are in it most of the time.
        half = min(0.75 * distance + 0.5, 2.1)
        direction = 1 if k % 2 == 0 else -1
        actors.append(
            Actor(
                start=np.array([x, -half * direction, 0.0]),
                end=np.array([x, half * direction, 0.0]),
                speed_mps=cfg.actor_speed_mps * rng.uniform(0.85, 1.15),
                height_m=cfg.actor_height_m * rng.uniform(0.95, 1.05),
                radius_m=cfg.actor_radius_m,
                # Start where the actor is about to walk into the view (s ~ 0.25-0.4).
                phase=rng.uniform(0.25, 0.45) + k / cfg.actors,  # staggered: one is in view
                texture=tex("cloth", 0.6),
                head_texture=tex("cloth", 0.3),
            )
        )
    return Scene(boxes, textures, actors, room_faces)
