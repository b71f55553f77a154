"""Pinhole cameras, the known presets, and undistortion.

Intrinsics follow OpenCV: ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels,
with the centre of the top-left pixel at (0, 0); distortion is OpenCV's
``(k1, k2, p1, p2, k3)`` radial-tangential model.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numba import carray, types
from numba.extending import intrinsic

from nidtools.config import DatasetConfig
from nidtools.errors import ConfigError
from nidtools.jit import njit


@njit
def _seen_at(
    x: float, y: float, z: float, intrinsics: tuple[float, float, float, float],
    size: tuple[int, int], near_m: float, far_m: float, depth_m: np.ndarray, stride: int,
    margin32: np.float32,
) -> bool:  # fmt: skip
    """The rule of :meth:`PinholeCamera.sees` for one camera-frame point and a measured
    depth, with numpy's arithmetic on the same dtypes (the depth and margin in float32)."""
    fx, fy, cx, cy = intrinsics
    width, height = size
    h, w = depth_m.shape
    if not (z > near_m and z < far_m):
        return False
    u = fx * x / z + cx
    v = fy * y / z + cy
    if not (u >= -0.5 and u < width - 0.5 and v >= -0.5 and v < height - 0.5):
        return False
    ui = min(max(int(np.rint(u / stride)), 0), w - 1)
    vi = min(max(int(np.rint(v / stride)), 0), h - 1)
    measured = np.float32(depth_m[vi, ui])
    return bool(measured > 0 and z <= np.float64(measured + margin32))


@njit
def _seen_in_depth(
    p: np.ndarray,
    intrinsics: tuple[float, float, float, float],
    size: tuple[int, int],
    near_m: float,
    far_m: float,
    depth_m: np.ndarray,
    stride: int,
    margin_m: float,
) -> np.ndarray:
    """:meth:`PinholeCamera.sees` for (N, 3) camera-frame points and a measured depth."""
    margin32 = np.float32(margin_m)
    out = np.zeros(p.shape[0], np.bool_)
    for i in range(p.shape[0]):
        out[i] = _seen_at(
            p[i, 0], p[i, 1], p[i, 2], intrinsics, size, near_m, far_m, depth_m, stride,
            margin32,
        )  # fmt: skip
    return out


@intrinsic
def _float32_pointer(typingctx, address):  # type: ignore[no-untyped-def]
    """The data of a float32 array known by its address (int64), as a typed pointer."""
    sig = types.CPointer(types.float32)(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float32)))

    return sig, codegen


@njit
def _shares_seen_in_depths(
    points_world: np.ndarray,
    T_world_cams: np.ndarray,
    addresses: np.ndarray,
    shape: tuple[int, int],
    intrinsics: tuple[float, float, float, float],
    size: tuple[int, int],
    near_m: float,
    far_m: float,
    stride: int,
    margin_m: float,
) -> np.ndarray:
    """(K,) share of (N, 3) world points that each of K cameras sees, with its depth
    (K C-contiguous float32 arrays of ``shape``, by address: see :class:`DepthViews`)."""
    margin32 = np.float32(margin_m)
    n = points_world.shape[0]
    out = np.zeros(T_world_cams.shape[0])
    for k in range(T_world_cams.shape[0]):
        T = T_world_cams[k]
        depth = carray(_float32_pointer(addresses[k]), shape)  # type: ignore[call-arg]
        seen = 0
        for i in range(n):
            # R^T (p - t), each coordinate a sum in a fixed order.
            dx = points_world[i, 0] - T[0, 3]
            dy = points_world[i, 1] - T[1, 3]
            dz = points_world[i, 2] - T[2, 3]
            x = dx * T[0, 0] + dy * T[1, 0] + dz * T[2, 0]
            y = dx * T[0, 1] + dy * T[1, 1] + dz * T[2, 1]
            z = dx * T[0, 2] + dy * T[1, 2] + dz * T[2, 2]
            if _seen_at(x, y, z, intrinsics, size, near_m, far_m, depth, stride, margin32):
                seen += 1
        out[k] = seen / n if n else 0.0
    return out


class DepthViews:
    """Measured depths of views (keyframes), kept for :meth:`PinholeCamera.seen_shares`.

    The compiled test reads each depth by its address, so that K views cost one call
    rather than K (numba's typed lists would do it safely but compile their own methods
    in every process, 0.6-1.6 s). This object keeps every depth it was given alive, as a
    C-contiguous float32 array (the caller's own when it is one already), so the
    addresses stay valid for as long as it lives. Views are only ever appended.
    """

    def __init__(self) -> None:
        self._depths: list[np.ndarray] = []
        self._addresses = np.zeros(16, dtype=np.int64)

    def __len__(self) -> int:
        return len(self._depths)

    @property
    def shape(self) -> tuple[int, int]:
        return self._depths[0].shape if self._depths else (0, 0)  # type: ignore[return-value]

    @property
    def addresses(self) -> np.ndarray:
        """(K,) int64 data addresses, in order."""
        return self._addresses[: len(self._depths)]

    def append(self, depth_m: np.ndarray) -> None:
        """Keep a (H, W) depth (float32 metres, 0 invalid), the same size as the others."""
        depth = np.ascontiguousarray(depth_m, dtype=np.float32)
        if depth.ndim != 2 or (self._depths and depth.shape != self.shape):
            raise ValueError(f"depth of shape {depth.shape}, the others {self.shape}")
        if len(self._depths) == len(self._addresses):
            self._addresses = np.concatenate([self._addresses, np.zeros_like(self._addresses)])
        self._addresses[len(self._depths)] = depth.ctypes.data
        self._depths.append(depth)


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of a pinhole camera with optional OpenCV distortion."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = field(default=())
    """OpenCV (k1, k2, p1, p2, k3); empty when the images are undistorted."""

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def is_distorted(self) -> bool:
        return any(abs(c) > 0 for c in self.distortion)

    def backproject(self, u: np.ndarray, v: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points of pixels at column ``u``, row ``v`` and depth
        ``depth_m`` (each (N,), metres); the dtype follows the inputs."""
        return np.stack(
            [(u - self.cx) / self.fx * depth_m, (v - self.cy) / self.fy * depth_m, depth_m],
            axis=-1,
        )

    def project(
        self, points_cam: np.ndarray, min_depth_m: float = 0.05
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Continuous pixel coordinates of camera-frame points (N, 3).

        Returns ``(u, v, in_front)``: (N,) columns and rows, and (N,) bool for points
        farther than ``min_depth_m`` along z. The others get finite, meaningless
        coordinates, so callers mask with ``in_front``.
        """
        z = points_cam[:, 2]
        in_front = z > min_depth_m
        z_safe = np.where(in_front, z, 1.0)
        u = self.fx * points_cam[:, 0] / z_safe + self.cx
        v = self.fy * points_cam[:, 1] / z_safe + self.cy
        return u, v, in_front

    def sees(
        self,
        points_world: np.ndarray,
        T_world_cam: np.ndarray,
        depth_m: np.ndarray | None = None,
        *,
        depth_stride: int = 1,
        margin_m: float = 0.0,
        near_m: float = 0.05,
        far_m: float | None = None,
    ) -> np.ndarray:
        """Which world points this camera sees from ``T_world_cam``: the one "is this
        point seen" rule of nidtools (mesh culling, keyframe overlap, evaluation culling).

        A point is seen when it lies in front (``near_m`` < z, and z < ``far_m`` if
        given), inside the image (pixel centres within half a pixel of it), and, given
        the depth the camera measured, not hidden behind it: z <= measured + ``margin_m``
        at its nearest pixel, where something was measured.

        Args:
            points_world: (N, 3) points, world frame, metres.
            T_world_cam: (4, 4) camera-to-world pose, or (P, 4, 4) poses (then no
                ``depth_m``).
            depth_m: (H / depth_stride, W / depth_stride) measured depth, 0 invalid.

        Returns:
            (N,) bool, or (P, N) for P poses.
        """
        T = np.asarray(T_world_cam, dtype=np.float64)
        pts = np.asarray(points_world, dtype=np.float64)
        if T.ndim == 3:
            if depth_m is not None:
                raise ValueError("depth_m goes with one pose")
            # (P, N, 3) camera-frame points: R^T (p - t) for every pose at once.
            p = np.einsum("pji,pnj->pni", T[:, :3, :3], pts[None] - T[:, None, :3, 3])
            ok = self._in_image(p.reshape(-1, 3), near_m, far_m)[2]
            return ok.reshape(p.shape[:2])
        p = (pts - T[:3, 3]) @ T[:3, :3]
        if depth_m is not None:  # the hot path (keyframe overlaps): one compiled pass
            intrinsics = (float(self.fx), float(self.fy), float(self.cx), float(self.cy))
            far = np.inf if far_m is None else float(far_m)
            return _seen_in_depth(
                np.ascontiguousarray(p), intrinsics, (self.width, self.height), float(near_m),
                far, np.asarray(depth_m, dtype=np.float32), int(depth_stride), float(margin_m),
            )  # fmt: skip
        return self._in_image(p, near_m, far_m)[2]

    def seen_shares(
        self,
        points_world: np.ndarray,
        T_world_cams: np.ndarray,
        depths: DepthViews,
        *,
        depth_stride: int = 1,
        margin_m: float = 0.0,
        near_m: float = 0.05,
        far_m: float | None = None,
    ) -> np.ndarray:
        """Share of the world points that each of the first K views sees: :meth:`sees`
        with each view's measured depth, all K in one compiled pass (keyframe overlaps:
        one :meth:`sees` per keyframe cost about 28 us, 11 ms a call at 400 keyframes).

        Args:
            points_world: (N, 3) points, world frame, metres.
            T_world_cams: (K, 4, 4) camera-to-world poses of the first K of ``depths``.
            depths: the views' (H / depth_stride, W / depth_stride) measured depths.

        Returns:
            (K,) float64 shares in [0, 1] (0 for no points). A point's camera
            coordinates are summed in a fixed order, not by numpy's matrix product, so a
            point within rounding of an edge may count where :meth:`sees` would not.
        """
        T = np.ascontiguousarray(T_world_cams, dtype=np.float64).reshape(-1, 4, 4)
        if len(T) > len(depths):
            raise ValueError(f"{len(T)} poses but {len(depths)} depths")
        intrinsics = (float(self.fx), float(self.fy), float(self.cx), float(self.cy))
        return _shares_seen_in_depths(
            np.ascontiguousarray(points_world, dtype=np.float64).reshape(-1, 3), T,
            depths.addresses[: len(T)], depths.shape, intrinsics, (self.width, self.height),
            float(near_m), np.inf if far_m is None else float(far_m), int(depth_stride),
            float(margin_m),
        )  # fmt: skip

    def _in_image(
        self, points_cam: np.ndarray, near_m: float, far_m: float | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u, v, ok = self.project(points_cam, min_depth_m=near_m)
        if far_m is not None:
            ok &= points_cam[:, 2] < far_m
        ok &= (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)
        return u, v, ok

    def undistorted(self) -> PinholeCamera:
        """The same camera with distortion removed (what :class:`Undistorter` outputs)."""
        return replace(self, distortion=())

    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "distortion": list(self.distortion),
        }

    @classmethod
    def from_dict(cls, d: dict) -> PinholeCamera:
        """The camera of a mapping (an ``intrinsics.yaml``, a frames file's camera group,
        a checkpoint's), checked: positive sizes and focal lengths, every value finite
        (an ``fx: .nan`` was stored by preprocess and broke slam).

        Raises:
            ConfigError: a key missing, or a value malformed or out of range.
        """
        try:
            cam = cls(
                width=int(d["width"]),
                height=int(d["height"]),
                fx=float(d["fx"]),
                fy=float(d["fy"]),
                cx=float(d["cx"]),
                cy=float(d["cy"]),
                distortion=tuple(float(c) for c in np.ravel(d.get("distortion", ()))),
            )
        except KeyError as exc:
            raise ConfigError(f"camera intrinsics lack {exc.args[0]!r}") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise ConfigError(f"camera intrinsics are malformed: {exc}") from None
        for name in ("width", "height", "fx", "fy"):
            value = getattr(cam, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"camera intrinsics: {name} {value} is not a positive number")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(cam, name)):
                raise ConfigError(f"camera intrinsics: {name} {getattr(cam, name)} is not finite")
        if not all(np.isfinite(cam.distortion)):
            raise ConfigError(f"camera intrinsics: distortion {cam.distortion} is not finite")
        return cam


KINECT_FOCAL_PX = 525.0
"""Focal length of a Kinect-like camera at 640 px width (the ROS default calibration)."""


def kinect_focal_px(width: int) -> float:
    """The Kinect focal length scaled to an image ``width`` pixels wide."""
    return KINECT_FOCAL_PX * width / 640.0


DEPTH_NOISE_MODEL = (0.0012, 0.0019, 0.4)
"""``(a, b, z0)`` of the axial depth noise of a Kinect-like structured-light sensor,
``sigma(z) = a + b (z - z0)^2`` metres (Nguyen et al. 2012): 1.9 mm at 1 m, 14 mm at 3 m.
Motion masks, the alignment's geometric weights and ``nid synth``'s sensor share it."""


def depth_sigma_m(z_m: np.ndarray | float) -> np.ndarray | float:
    """Axial noise (1 sigma, metres) of a Kinect-like sensor at depth ``z_m`` (an array
    or a number, the same back)."""
    a, b, z0 = DEPTH_NOISE_MODEL
    return a + b * (z_m - z0) ** 2


#: Calibrations of the public datasets (TUM: ROS default calibration, as used by
#: NICE-SLAM and the TUM site; Bonn: the dataset's published calibration; Replica:
#: NICE-SLAM's rendering camera).
CAMERA_PRESETS: dict[str, PinholeCamera] = {
    "freiburg1": PinholeCamera(
        640, 480, 517.3, 516.5, 318.6, 255.3, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)
    ),
    "freiburg2": PinholeCamera(
        640, 480, 520.9, 521.0, 325.1, 249.7, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)
    ),
    # fr3 images are already undistorted by the dataset.
    "freiburg3": PinholeCamera(640, 480, 535.4, 539.2, 320.1, 247.6),
    # Bonn RGB-D Dynamic: depth registered to colour; the small distortion is
    # not applied by the dataset.
    "bonn": PinholeCamera(
        640,
        480,
        542.822841,
        542.576870,
        315.593520,
        237.756098,
        (0.039903, -0.099343, -0.000730, -0.000144, 0.0),
    ),
    "replica": PinholeCamera(1200, 680, 600.0, 600.0, 599.5, 339.5),
}


def camera_from_config(cfg: DatasetConfig) -> PinholeCamera | None:
    """The camera a config names explicitly: ``dataset.intrinsics``, else the preset
    ``dataset.camera``; ``None`` when it says ``auto`` (the dataset decides)."""
    if cfg.intrinsics is not None:
        i = cfg.intrinsics
        return PinholeCamera(i.width, i.height, i.fx, i.fy, i.cx, i.cy, tuple(i.distortion))
    if cfg.camera != "auto":
        return camera_preset(cfg.camera)
    return None


def camera_preset(name: str) -> PinholeCamera:
    """The :data:`CAMERA_PRESETS` entry of a ``dataset.camera`` name (the one list)."""
    if name not in CAMERA_PRESETS:
        raise ConfigError(
            f"dataset.camera: {name!r} is not a camera preset; known: auto, "
            f"{', '.join(CAMERA_PRESETS)}"
        )
    return CAMERA_PRESETS[name]


class Undistorter:
    """Removes lens distortion from colour and depth, keeping the same ``K``.

    Colour is resampled bilinearly. Depth is resampled with nearest neighbour, so
    no depth value is invented by blending a foreground and a background pixel;
    pixels that map outside the source image get depth 0 (invalid).
    """

    def __init__(self, camera: PinholeCamera):
        self._map_x, self._map_y = cv2.initUndistortRectifyMap(
            camera.K,
            np.asarray(camera.distortion, dtype=np.float64),
            None,
            camera.K,
            (camera.width, camera.height),
            cv2.CV_32FC1,
        )

    def color(self, color_rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 -> (H, W, 3) uint8, undistorted."""
        return cv2.remap(
            color_rgb, self._map_x, self._map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )

    def depth(self, depth_m: np.ndarray) -> np.ndarray:
        """(H, W) float32 metres -> (H, W) float32 metres, undistorted (0 outside)."""
        return cv2.remap(
            depth_m,
            self._map_x,
            self._map_y,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )
