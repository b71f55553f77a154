"""Typed configuration: dataclasses per stage, YAML presets, ``key=value`` overrides.

A resolved :class:`Config` is built in layers, later ones winning:

1. the dataclass defaults below,
2. the YAML presets or files given with ``--config`` (a preset is named by its
   file stem in ``configs/``: ``tum``, ``bonn``, ``replica``), in order; when none
   is given, the stage may pick the preset that fits the dataset layout,
3. the command's own flags (``--model``, ``--start``, ...),
4. ``--set section.key=value`` overrides, values parsed as YAML scalars or lists.

Every artifact stores ``config_to_yaml(config)``, the fully resolved result, so any
output says how it was made. Configs are stored as plain data with a schema
version, never pickled.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import reprlib
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import yaml

from nidtools.errors import ConfigError

CONFIG_SCHEMA_VERSION = 1
MAX_SHOWN_CHARS = 200
"""Error messages show at most this much of a value."""


@dataclass(frozen=True)
class In:
    """The range a config value must lie in, in interval notation, e.g. ``In("(0, 2]")``
    (``inf`` for no bound); checked where the value is read (:func:`from_dict`)."""

    interval: str

    def _bounds(self) -> tuple[float, float, bool, bool]:
        lo_s, hi_s = self.interval[1:-1].split(",")
        return float(lo_s), float(hi_s), self.interval[0] == "(", self.interval[-1] == ")"

    def check(self, value: Any, where: str) -> None:
        lo, hi, lo_open, hi_open = self._bounds()
        below = value < lo or (lo_open and value == lo)
        above = value > hi or (hi_open and value == hi)
        if below or above or value != value:  # NaN is in no range
            raise ConfigError(f"{where} = {_shown(value)} is out of range: it must be in {self}")

    def __str__(self) -> str:
        return self.interval


@dataclass(frozen=True)
class Registered:
    """The value must name an entry of a registry of :mod:`nidtools.registry`
    (``frontends``, ``map_kinds``, ``layouts``, ``segmenters``): nidtools' own, an
    installed plug-in's, or one registered at run time; checked where the value is read."""

    registry: str

    def check(self, value: Any, where: str) -> None:
        from nidtools.registry import REGISTRIES

        REGISTRIES[self.registry].check(value, where)

    def __str__(self) -> str:
        return f"a name of {self.registry}"


Positive = Annotated[float, In("(0, inf)")]
NonNegative = Annotated[float, In("[0, inf)")]
Share = Annotated[float, In("[0, 1]")]
Count = Annotated[int, In("[0, inf)")]
AtLeastOne = Annotated[int, In("[1, inf)")]


def _shown(value: Any) -> str:
    """``repr(value)``, cut to :data:`MAX_SHOWN_CHARS` (a value may be huge: a YAML
    list of a million items)."""
    shorten = reprlib.Repr()
    shorten.maxstring = shorten.maxother = MAX_SHOWN_CHARS
    text = shorten.repr(value)
    return text if len(text) <= MAX_SHOWN_CHARS else text[: MAX_SHOWN_CHARS - 3] + "..."


# --------------------------------------------------------------------------- dataset
@dataclass
class IntrinsicsConfig:
    """Explicit pinhole intrinsics, overriding any preset."""

    fx: Positive
    fy: Positive
    cx: float
    cy: float
    width: AtLeastOne
    height: AtLeastOne
    distortion: list[float] = field(default_factory=list)
    """OpenCV (k1, k2, p1, p2, k3); empty for undistorted images."""


@dataclass
class DatasetConfig:
    """How a dataset folder is read."""

    layout: Annotated[str, Registered("layouts")] = "auto"
    """Folder layout, one of :data:`nidtools.datasets.LAYOUTS` (``tum``, ``replica``,
    ``folder``); ``auto`` detects it from the files present."""
    start: Count = 0
    """First frame (index into the associated frame list)."""
    end: AtLeastOne | None = None
    """One past the last frame; ``None`` reads to the end."""
    stride: AtLeastOne = 1
    """Take every ``stride``-th frame."""
    association_tolerance_s: NonNegative = 0.02
    """Largest colour-depth timestamp difference (TUM tools use 0.02 s)."""
    gt_tolerance_s: NonNegative = 0.1
    """Ground truth is interpolated at a frame when the samples before and after it are at
    most this far apart (motion capture at 30 Hz, as Bonn's, is 0.033 s apart; at 100 Hz,
    as TUM's, 0.01 s); frames in longer gaps or outside its time range get none."""
    depth_scale: Positive | None = None
    """Depth PNG units per metre; ``None`` takes the layout's default (TUM 5000,
    Replica from ``cam_params.json``, a folder from its ``intrinsics.yaml``)."""
    camera: str = "auto"
    """Intrinsics preset, one of :data:`nidtools.camera.CAMERA_PRESETS` (``freiburg1/2/3``,
    ``bonn``, ``replica``); ``auto`` reads ``freiburg1/2/3`` or ``bonn`` from the folder
    name."""
    intrinsics: IntrinsicsConfig | None = None
    """Explicit intrinsics; win over ``camera``."""
    undistort: bool = True
    """Undistort frames of cameras with lens distortion (TUM fr1/fr2). ``false`` ignores
    the distortion and uses the images as they are."""
    max_depth_scale_check_m: Positive = 20.0
    """A first frame whose median depth is outside [0.05 m, this] is refused as a wrong
    depth scale."""


# ------------------------------------------------------------------------ preprocess
@dataclass
class DepthRevisionConfig:
    """Paper, Method A: remove depth at discontinuities and outside the sensor's range."""

    enabled: bool = True
    tau1_m: Positive = 0.1
    """Gradient threshold tau_1 (metres per pixel): where the depth jumps by more, the
    farther pixel of the pair (the next one in the gradient direction) is zeroed."""
    min_depth_m: NonNegative = 0.1
    max_depth_m: Positive = 8.0


@dataclass
class RefineConfig:
    """Paper, Method A: depth-guided refinement of the mask edges."""

    enabled: bool = True
    radius_px: Count = 5
    """Half-size of the square window around each boundary pixel."""
    min_valid_share: Share = 0.5
    """Refine a connected mask part only if this share of its pixels has valid depth
    (0 = always, as the paper states it); see :mod:`nidtools.preprocess.refine`."""


@dataclass
class PreprocessConfig:
    """``nid preprocess``. Each segmenter's settings are the section of its name
    (``preprocess.yolo``, ``preprocess.masks``), in the backend's config class beside it
    (:data:`nidtools.preprocess.segmenter.BACKENDS`); this module knows no backend and
    keeps those sections as given (:attr:`backend_keys`) for the stage to check and fill
    in (:func:`nidtools.preprocess.segmenter.with_segmenter_configs`)."""

    segmenter: Annotated[str, Registered("segmenters")] = "yolo"
    """What marks dynamic objects: a name of
    :data:`nidtools.preprocess.segmenter.BACKENDS` (``yolo``, ``masks``, ``none``)."""
    depth_revision: DepthRevisionConfig = field(default_factory=DepthRevisionConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    compression: Annotated[int, In("[0, 9]")] = 1
    """gzip level of the frames artifact (0-9); 1 is fast and already compact. A frame's
    image that deflate does not halve (a camera's colour) is stored as it is
    (:data:`nidtools.artifacts.frames.RAW_ABOVE`)."""
    threads: Count = 0
    """CPU threads (``--threads``); 0 = what this process may use (its CPU affinity,
    cgroup quota and ``OMP_NUM_THREADS``; see :mod:`nidtools.threads`)."""
    backend_keys: dict[str, Any] = field(default_factory=dict, repr=False, metadata={"open": True})
    """The segmenters' sections by name, as plain data (written into the section itself)."""

    open_section: ClassVar[bool] = True


# ----------------------------------------------------------------------------- synth
@dataclass
class SynthConfig:
    """The synthetic dynamic scene of ``nid synth`` (see :mod:`nidtools.synth`)."""

    frames: AtLeastOne = 100
    fps: Positive = 30.0
    width: Annotated[int, In("[8, inf)")] = 640
    height: Annotated[int, In("[8, inf)")] = 480
    focal_px: Positive | None = None
    """Focal length in pixels; ``None`` scales 525 px (a Kinect's) with the width."""
    seed: Count = 0
    actors: Count = 2
    """Number of walking people; 0 renders a static scene."""
    actor_speed_mps: NonNegative = 1.0
    """Walking speed; ~0.1 gives the TUM "sitting" regime, ~1 the "walking" one."""
    actor_height_m: Positive = 1.75
    actor_radius_m: Positive = 0.22
    actor_distance_m: list[Positive] = field(default_factory=lambda: [1.3, 2.2])
    """Distance of each actor's walking line from the camera's start (cycled); closer
    actors cover more of the frame (1.0-1.5 m: 20-40% in many frames)."""
    objects: Count = 0
    """Boxes pushed back and forth across the floor: movers that are not people, so a
    segmenter that knows only people misses them (their masks are in ``masks/``, not
    in ``masks_people/``)."""
    object_speed_mps: NonNegative = 0.4
    object_distance_m: list[Positive] = field(default_factory=lambda: [1.75])
    """Distance of each object's line from the camera's start (cycled), between the
    default people's lines."""
    camera_speed: NonNegative = 1.0
    """Scales how fast the hand-held camera path moves (1 = about 0.25 m/s, 30 deg/s)."""
    camera_amplitude_m: NonNegative = 0.35
    camera_motion: Literal["handheld", "rotation", "loop"] = "handheld"
    """``handheld``: a smooth hand-held sway in front of the table; ``rotation``: fast
    roll/pitch/yaw turns in place, like TUM fr1/rpy; ``loop``: one closed lap through
    the room that ends where it started (the lap lasts the whole sequence)."""
    noise: bool = True
    """Kinect-like depth noise (sigma growing with z^2), missing depth at edges, at
    grazing angles and past the range, and slight colour noise. False renders exact
    depth and colour."""
    exposure: NonNegative = 0.0
    """Auto-exposure: each frame's colour is scaled by a gain that wanders smoothly
    within ``exp(+-exposure)`` (0: a fixed exposure). Real sensors' auto-exposure
    swings as people pass in front of them (on the Bonn crowd the static background's
    mean brightness went 114-163 of 255); 0.25 reproduces that."""
    max_range_m: Positive = 5.0
    min_range_m: NonNegative = 0.4
    mesh_cell_m: Positive = 0.05
    """Edge of the grid cells the ground-truth mesh is made of."""


# ------------------------------------------------------------------------------ slam
@dataclass
class MapConfig:
    """The neural map (paper, Method C): ``kind`` picks the representation, and the keys
    here hold for every kind.

    Each kind's own keys (the grids' resolutions, say) are in its config class, a
    subclass of this one that lives beside the map class
    (:data:`nidtools.slam.mapping.maps.MAP_KINDS`; ``grids``: :class:`GridMapConfig
    <nidtools.slam.mapping.maps.grids.GridMapConfig>`). This module knows no kind: it keeps the
    section's other keys as given (:attr:`kind_keys`), and the slam stage resolves the
    section into the kind's class (:func:`nidtools.slam.mapping.maps.map_config`), which checks
    them, fills in its defaults and refuses keys it does not know, before any output is
    written. Stored configs hold the resolved section, every key at its value.
    """

    kind: Annotated[str, Registered("map_kinds")] = "grids"
    """The representation (:data:`nidtools.slam.mapping.maps.MAP_KINDS`); ``grids``: NICE-SLAM's
    dense feature grids with MLP decoders, the paper's map."""
    bounds: list[float] | None = None
    """[xmin, ymin, zmin, xmax, ymax, zmax] in metres (the output frame); None derives the
    extent from the depth of the first frame and grows it as the camera sees further."""
    margin_m: NonNegative = 0.3
    """Space kept around observed points when the extent is derived or grown."""
    max_memory_mb: Positive | None = None
    """The map's budget: growth that would take it past this much memory (parameters,
    gradients and optimiser state) is refused with a warning and counted, and a frame
    whose view would need it is treated as lost (a runaway track must not grow the map
    until the machine runs out of memory). None: a quarter of the memory the process may
    use (the machine's, or its cgroup's limit), at most 8 GB; with the default grids 1 GB
    covers about 1300 m^3 (an 18 x 18 x 4 m floor)."""
    kind_keys: dict[str, Any] = field(default_factory=dict, repr=False, metadata={"open": True})
    """The section's other keys, for the kind to check (empty once resolved); written
    into the section itself, not under this name."""

    open_section: ClassVar[bool] = True
    """This class takes any further key into :attr:`kind_keys`; a kind's subclass does
    not (it refuses unknown keys, as every other section does)."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.open_section = False


@dataclass
class RenderConfig:
    """Ray sampling (paper, Method C)."""

    n_strat: AtLeastOne = 16
    """M_strat stratified samples per ray, from near_m to far_factor x measured depth.
    16 (NICE-SLAM: 32): on the synthetic room, 3 mapping steps with 16 + 16 samples
    gave the mesh that 2 steps with 32 + 16 gave (1.99 / 1.82 cm against 1.97 / 1.85
    cm, uniform pixels) at the same cost, and more steps pay off more than more samples."""
    n_surf: Count = 16
    """M_surf samples within tau3_m of the surface."""
    tau3_m: Positive = 0.05
    near_m: NonNegative = 0.05
    far_factor: Positive = 1.2
    drop_outside: bool = True
    """Drop samples outside the map's box before any network runs (paper: "points
    outside these grids are excluded"); false queries them (clamped to the border)."""


@dataclass
class FeatureConfig:
    """ORB features of the ``hybrid`` front-end (``nidtools/slam/alignment/features.py``): matched
    against the reference keyframe, solved by RANSAC PnP on its depth; the pose guides
    and anchors the dense alignment."""

    n_features: AtLeastOne = 1000
    """ORB keypoints per frame (at most)."""
    n_levels: AtLeastOne = 8
    """Levels of ORB's image pyramid (each 1/1.2 the size of the one above it). Measured
    (hybrid, ATE cm, 8 -> 4 levels, 2026-12-22): the crowd on fr1/rpy from 600 2.24 ->
    14.2 (27 frames lost), the one on the first 200 4.24 -> 3.51, the other six within
    0.03; ORB 1.2-1.5 ms faster of 5.9-6.4."""
    first_level: Count = 0
    """Halvings of the image before ORB runs (0: full size; 1: 320x240 for a 640x480
    camera, the dense alignment's finest level). The pixel settings here stay in
    full-size pixels (the mask's dilation rounded up to whole pixels of the smaller
    image); keypoints come back in full-size pixel coordinates. Measured (hybrid,
    ATE cm, 0 -> 1 with 4 levels, 2026-12-22): fr1/rpy first 200 1.78 -> 1.73, from 600
    0.95 -> 0.98, fr1/xyz 0.392 -> 0.387, the crowds 4.24 -> 3.63 and 2.24 -> 2.34,
    synthetic hand-held 0.186 -> 0.197, fast rotation 0.286 -> 0.287, loop 0.323 -> 0.325;
    the view of a frame 11.6-12.9 -> 7.5-8.1 ms (fr1/rpy) and 16.3-24.0 -> 7.6-8.5 (the
    crowd from 600). Better on three, worse on five: not the default. With ``reproj_px``
    and ``sigma_px`` doubled as well, the crowd from 600 went to 4.08. Over ten start
    frames (the first k dropped, k = 0-9, tracking only; 2026-12-22) the crowds are worse
    with it: the one on the first 200 3.26-3.71 cm (mean 3.52) -> 3.55-4.63 (3.77), worse
    from nine starts of ten; the one from 600 the same outcome from nine starts (within
    0.1 cm) and from start 9 3.93 -> 6.86 cm with 22 frames lost."""
    fast_threshold: AtLeastOne = 12
    """FAST corner threshold (OpenCV's default is 20; lower keeps corners in dim or
    blurred frames)."""
    mask_dilate_px: Count = 7
    """Keypoints within this many pixels of the dynamic mask are dropped."""
    ratio: Annotated[float, In("(0, 1]")] = 0.8
    """Lowe's ratio test on the two nearest descriptors."""
    reproj_px: Positive = 3.0
    """RANSAC inlier threshold (pixels)."""
    ransac_iterations: AtLeastOne = 200
    min_inliers: Annotated[int, In("[6, inf)")] = 25
    """Fewer PnP inliers than this: no feature hypothesis for the frame."""
    sigma_px: Positive = 1.5
    """Noise of a matched keypoint, for the anchors in the dense alignment."""
    anchor_weight: NonNegative = 4.0
    """Weight of one anchor residual against one dense residual."""


@dataclass
class LostConfig:
    """When a tracked frame counts as lost (``nidtools/slam/tracking/lost.py``): it is then
    re-tracked from other hypotheses, and if none holds it is logged as lost and kept out
    of the keyframes and the map."""

    enabled: bool = True
    max_speed_mps: Positive = 3.0
    """Camera speed no hand-held or robot camera reaches in a frame's time."""
    max_turn_dps: Positive = 360.0
    """Turn rate (deg/s) past any recorded in TUM fr1/rpy (about 190 deg/s)."""
    min_overlap: Share = 0.2
    """Share of the frame's static pixels matched in the reference keyframe, among those
    it could compare (``Overlap.support``: pixels on its holes, movers and depth edges
    do not count, so the share holds at any resolution), below which the alignment is
    not trusted. (Of all static pixels, as R_o is, 128x96 synthetic frames matched only
    12-20% where 640x480 TUM frames match 50-85%: a frame-size effect, not a failure.)"""
    max_feature_gap_m: Positive = 0.1
    max_feature_gap_deg: Positive = 5.0
    """Disagreement with a strong feature pose (PnP, ``2 * features.min_inliers``
    inliers) beyond which the dense result is not trusted."""
    hypotheses: Count = 3
    """Older keyframes (most overlapping the predicted view) tried for a lost frame."""


@dataclass
class TrackingConfig:
    """Tracking: dense RGB-D pre-alignment, then neural refinement (paper eq. 6)."""

    frontend: Annotated[str, Registered("frontends")] = "dense"
    """The tracker (``nidtools.slam.tracking.frontends.FRONTENDS``): ``dense``, coarse-to-fine
    RGB-D alignment to the reference keyframe from a constant-velocity guess; ``hybrid``,
    ORB features matched to the keyframe first (RANSAC PnP on its depth), whose pose
    starts the dense alignment, whose inliers anchor it, and which wins where many
    features agree on a pose the dense solution stays far from. ``dense`` by default: on
    TUM and the synthetic rooms the two agree (fr1/rpy first 200 1.77 against 1.78 cm)
    and hybrid costs an ORB extraction and a PnP per frame; the ``bonn`` preset takes
    ``hybrid`` (``docs/decisions/2026-12-17-tracking-frontend.md``)."""
    features: FeatureConfig = field(default_factory=FeatureConfig)
    lost: LostConfig = field(default_factory=LostConfig)

    pyramid_levels: AtLeastOne = 3
    first_level: Count = 1
    """Halvings of the image before the finest level used (1: 320x240 for a 640x480 camera)."""
    wide_levels: Count = 1
    """Coarser pyramid levels (each with the coarsest level's iterations and gate) added
    for a frame that comes more than ``wide_after_s`` after the last tracked one: frames
    were dropped (``slam.pace: realtime``) or the camera is slow, the motion model's
    guess is further off, and a coarser level widens the alignment's basin. Frames as
    they come at 30 Hz never use them, so offline runs are the same bit for bit.
    Measured (ATE cm, 0 -> 1, the frames a realtime run tracked replayed, and every 3rd
    frame): ``docs/decisions/2026-12-18-realtime-pace.md``."""
    wide_after_s: Positive = 0.05
    """Time gap past which a frame is aligned with ``wide_levels`` (1.5 frames at 30 Hz)."""
    iterations: list[Count] = field(default_factory=lambda: [12, 8, 6])
    """Gauss-Newton iterations per pyramid level, coarsest first."""
    photo_weight: NonNegative = 1.0
    sigma_geo_m: Positive = 0.01
    depth_noise: NonNegative = 0.0
    """Multiple of the sensor's axial depth noise (``camera.DEPTH_NOISE_MODEL``, both
    depths) added to ``sigma_geo_m`` in quadrature in each point-to-plane residual's
    sigma (ours; 0: ``sigma_geo_m`` alone, the weight of a point at 4 m that of one at
    1 m). At 3-4 m, where the Bonn crowd's background is, a structured-light sensor's
    depth is 5-10x noisier than at 1 m, and a constant sigma let that depth outvote the
    colour: pairs of that recording 10 frames apart, from the ground truth, 0.66 -> 0.42
    deg rotation error with the exposure fitted; with ``photo_gain``, tracking ATE over
    six start frames 6.3 -> 3.4 cm (``docs/decisions/2026-12-25-real-sensor.md``). The
    ``bonn`` preset sets 2; the default stays 0: where movers go unmasked (the
    quick-start's synthetic room without a segmenter) the weaker geometry let them pull
    the alignment, 3.1 -> 16.9 cm."""
    photo_gain: bool = False
    """Fit the exposure ratio of the two frames in the photometric terms (ours): the
    reference's intensity is compared with ``gain`` times the current one, ``gain`` the
    ratio of the Huber-weighted intensities the last step compared (:func:`odometry.align
    <nidtools.slam.alignment.odometry.align>`). Auto-exposure moved the Bonn crowd's static
    background 114-163 of 255 as people passed; unfitted, dense alignment turned the
    camera to explain it (photometric pairs 1.5x over-rotated, the issue's 1.2x on a
    static part), fitted 1.02x. Set by the ``bonn`` preset; not the default: on fr1/rpy
    with people pasted in (``bench/crowd.py``, ten start frames) it lost one start (3.58
    -> 4.35 cm mean, 10.8 at worst), on fr1/rpy's first 200 frames it changed nothing
    (1.75 cm)."""
    sigma_photo: Positive = 0.03
    max_points: AtLeastOne = 12000
    """Current-frame pixels used per pyramid level, at most (a regular subsample)."""
    gate_m: list[Positive] = field(default_factory=lambda: [0.2, 0.1, 0.05])
    """Largest point-to-reference depth difference of a geometric match, per pyramid
    level, coarsest first."""
    reference: Literal["last", "oldest"] = "oldest"
    """Keyframe each frame is aligned to: ``last``, the newest one; ``oldest``, the
    oldest keyframe whose overlap with the predicted view is within
    ``reference_ratio`` of the best (it carries the least drift). Measured (ATE cm, last
    -> oldest, dense front-end, 2026-12-17): fr1/rpy with three people pasted in
    (``bench/crowd.py``, 30-76% of the view) 5.89 -> 3.31 (first 200) and 3.80 -> 2.35
    (from 600); static fr1/rpy 1.80 -> 1.77 and 0.94 -> 0.95; synthetic hand-held 0.19 ->
    0.19, fast rotation 0.30 -> 0.29, 600-frame loop 0.30 -> 0.32."""
    reference_ratio: Share = 0.9
    prealign: bool = True
    """Dense RGB-D alignment to the reference keyframe (from the constant-velocity
    guess) before any neural steps. False tracks as NID-SLAM and NICE-SLAM do: only the
    neural steps (``neural_iters`` > 0), from the constant-velocity guess."""
    neural_iters: Count = 0
    """Adam steps of the paper's tracking loss (L_g_var + lambda_pt L_p) after the
    pre-alignment; 0 keeps the pre-aligned pose. Off by default: on TUM fr1/rpy, 5 steps
    raised ATE RMSE from 2.66 cm to 3.11 cm and doubled tracking time (the online-trained
    map renders depth ~1-2 cm off, worse than the keyframe's own measurement)."""
    n_rays: AtLeastOne = 200
    """N_t pixels per neural tracking step."""
    lambda_pt: NonNegative = 0.5
    lr: Positive = 0.001


@dataclass
class MappingConfig:
    """Mapping (paper eq. 5): grids, decoders and keyframe poses, optimised jointly."""

    every: AtLeastOne = 1
    """Run a mapping round every this many frames."""
    iters: Count = 2
    """Steps per round. Measured on the synthetic static room (100 frames, seeds 0-2,
    area sampling, 16 + 16 samples per ray): 2 steps per frame give mesh accuracy
    1.80-1.96 cm and completion 1.80-1.86 cm; 3 steps 1.69-1.81 / 1.63-1.70 cm for 1.35x
    the time (0.36 against 0.27 s per frame); 3 steps of 750 rays 1.85-1.89 / 1.79-1.85.
    Many short rounds beat few long ones at equal cost (uniform sampling: every 4th
    frame x 10 steps 1.98 / 1.99 cm against 1.86-2.07 / 1.84-1.87 for every frame x 2);
    10 steps per frame (the old default) cost 4x the time."""
    first_iters: Count = 30
    """Steps on the first frame, which builds the map from nothing (staged coarse to
    fine; 0.8-0.9 s at 640x480 on one core, fr1/xyz, 2026-12-22). Measured with 20
    (synthetic static room, seeds 0-2, 2026-12-22): after 100 frames the same mesh
    (accuracy 1.81-1.97 -> 1.83-1.92 cm, completion 1.80-1.87 -> 1.80-1.84 cm), after 10
    frames a worse one (completion 6.2-6.8 -> 7.5-9.5 cm, 49-55% -> 45-50% within 5 cm)."""
    final_iters: Count = 0
    """Iterations on all keyframes together after the last frame (ours): a last pass
    over the whole scene for the mesh; the trajectory does not depend on it."""
    n_rays: AtLeastOne = 1000
    """N pixels per iteration, spread over the selected keyframes."""
    pixel_sampling: Literal["area", "uniform"] = "area"
    """How a frame's pixels are drawn: ``area``, with probability proportional to
    depth^2, evenly over the surface they see (ours); ``uniform``, every valid pixel
    alike (NICE-SLAM). Measured on the synthetic static room (100 frames, 3 steps of
    1000 rays per frame, five seeds): mesh accuracy 1.80 cm against 1.99 cm (three
    seeds) uniform, completion 1.71 cm against 1.82 cm: most of the error sat on the
    far walls, which uniform sampling starves."""
    keyframes: AtLeastOne = 5
    """K keyframes per round (the current frame included)."""
    lambda_p: NonNegative = 0.2
    free_space_weight: NonNegative = 0.1
    """Weight of a direct occupancy term (ours; 0 = the paper's losses only): samples
    more than free_band_m in front of the measured depth are pushed towards empty,
    samples just behind it towards occupied. It keeps the occupancy sharp, so the
    0.5 level set that extract-mesh uses lies on the surface."""
    free_band_m: NonNegative = 0.02
    lr_grid: Positive = 0.01
    lr_decoder: Positive = 0.005
    selection: Literal["alternate", "overlap", "coverage"] = "alternate"
    """Keyframes per round (paper, Method B): ``alternate`` runs a coverage-based round
    (the keyframes that together cover the most of the scene) every
    ``coverage_period`` rounds and overlap-based rounds (random keyframes that overlap
    the current frame) in between."""
    coverage_period: AtLeastOne = 5
    refine_poses: bool = False
    """Refine the selected keyframes' poses with the map (paper eq. 5). Off by default:
    on TUM fr1/rpy it raised ATE RMSE from 2.66 cm to 3.55 cm (lr 5e-4) or 3.82 cm
    (lr 1e-4) and mapping time by half (measured with bench/bench_slam.py)."""
    lr_pose: Positive = 0.0005


@dataclass
class GraphConfig:
    """Local pose graph over keyframes (ours, as DVO-SLAM): each new keyframe is also
    aligned densely to older keyframes that overlap it, and the keyframe poses are
    solved by Gauss-Newton over all these relative-pose constraints."""

    enabled: bool = True
    edges: Count = 5
    """Older keyframes (besides the tracking reference) a new keyframe is aligned to. Each
    alignment costs about 7 ms inside tracking; 3 was measured and dropped (2026-12-22,
    ``bench/bench_spread.py``, ten start frames): the crowd from 600 a mean of 2.88 ->
    3.97 cm (one start lost the crowd: 10.9 cm, 22 frames lost), the crowd on the first
    200 3.58 -> 3.60."""
    min_overlap: Share = 0.3
    """Share of the new keyframe's points an older one must see to be a candidate."""
    min_inlier_share: Share = 0.3
    """Alignments matching fewer of the new keyframe's pixels are not used."""
    max_correction_m: Positive = 0.05
    max_correction_deg: Positive = 3.0
    """Alignments that move the new keyframe relative to the older one by more than
    this (from where the graph puts it) are taken as failures and not used."""
    iterations: AtLeastOne = 10


@dataclass
class BundleConfig:
    """Local bundle adjustment of keyframe poses on ORB landmarks after each new keyframe
    (``nidtools/slam/graph/bundle.py``, GTSAM's Levenberg-Marquardt)."""

    at: Literal["none", "end", "keyframes"] = "none"
    """When: ``end``, once over every keyframe after the last frame (the trajectory and
    the checkpoint's keyframes take the solution; tracking never sees it);
    ``keyframes``, over the newest ``window`` keyframes after each new one as well."""
    window: AtLeastOne = 8
    """Newest keyframes whose poses move (the others that see their landmarks are held)."""
    span: Count = 6
    """Newest older keyframes a new keyframe's features are matched against (besides the
    pose graph's loop candidates)."""
    sigma_px: Positive = 1.5
    """Noise of a keypoint (pixels)."""
    depth_noise: NonNegative = 0.0
    """Multiple of the sensor's axial depth noise a landmark's depth carries."""
    huber: Positive = 1.345
    """Huber kernel width, in sigmas."""
    dense_weight: NonNegative = 0.1
    """The pose graph's dense edges among the problem's keyframes join it, their
    information scaled by this (0: features only)."""
    iterations: AtLeastOne = 10
    min_observations: AtLeastOne = 30
    """Fewer observations than this in the window: no adjustment."""
    min_keyframe_observations: AtLeastOne = 20
    """A keyframe of the window with fewer observations is held where it is."""
    max_gap_m: Positive = 0.1
    max_gap_deg: Positive = 5.0
    """A pair's PnP pose this far from where the graph puts it associates nothing."""
    max_move_m: Positive = 0.3
    max_move_deg: Positive = 10.0
    """A solution that moves a keyframe more than this is not applied."""


@dataclass
class KeyframeConfig:
    """Keyframe insertion (paper, Method B)."""

    strategy: Literal["mask-guided", "overlap", "every"] = "mask-guided"
    """``mask-guided``: insert when R_d + R_o < tau2, with R_d the share of the frame
    under the dynamic mask and R_o its overlap with the last keyframe (in a static
    scene this is the overlap rule); ``overlap``: R_o < tau2; ``every``: every
    ``every_n`` frames (the ablation baselines)."""
    tau2: Annotated[float, In("(0, 2]")] = 0.6
    max_interval: AtLeastOne = 30
    """Also insert after this many frames without a keyframe, unless R_d exceeds
    ``max_dynamic_share`` (ours: keeps the tracking reference fresh)."""
    max_dynamic_share: Share = 0.3
    every_n: AtLeastOne = 10
    min_static_overlap: Share = 0.5
    """A frame whose static overlap with its reference keyframe (R_o) falls below this
    becomes a keyframe whatever its dynamic share (ours). The paper's rule alone starves
    in a crowd: with people on 30-65% of the view, R_d + R_o < tau2 needs R_o < 0.1-0.3,
    so frames were tracked against a keyframe they barely overlapped until the track
    jumped (Bonn crowd, 6 keyframes in 225 frames). In a static scene R_o < 0.5 already
    passes the paper's rule, so nothing changes there."""


@dataclass
class InpaintConfig:
    """Background inpainting of the dynamic region from keyframes (paper, Method A).
    Only frames that send a mapping round are inpainted (the repair feeds mapping),
    unless every frame's is saved or shown (``--save-inpainted``, a recording)."""

    enabled: bool = True
    max_keyframes: AtLeastOne = 5
    """Project this many of the nearest keyframes."""
    occlusion_margin_m: NonNegative = 0.05


@dataclass
class MotionConfig:
    """Geometric motion masks (``nidtools/slam/tracking/motion_masks.py``): pixels in front of the
    static surface the last keyframes saw join the frame's dynamic mask. Without any
    segmentation they take synth-walking from 55.9 to 0.80 cm ATE (0.64 with the
    ground-truth masks) and flag nothing on the static room
    (``docs/decisions/2026-12-22-motion-masks.md``)."""

    enabled: bool = True
    keyframes: AtLeastOne = 2
    """Keyframes whose static depth predicts the frame: the tracking reference and the
    ones before it."""
    sigmas: Positive = 3.0
    """A pixel is in front when nearer than predicted by this many noise sigmas
    (Kinect model, both depths' noise) ..."""
    min_margin_m: NonNegative = 0.06
    """... and by at least this much ..."""
    margin_ratio: NonNegative = 0.0
    """... and by at least this share of the predicted depth (ours): a pose 1-2 degrees
    off tilts a far wall's prediction by several centimetres, which the noise model does
    not allow for (the Bonn crowd's wall at 3.5 m was flagged over 15-20% of frames).
    The ``bonn`` preset sets 0.03 (10.5 cm at 3.5 m; motion-only share of a frame there
    3.61 -> 2.4%); 0 by default, since on fr1/rpy (first 200, six starts) 0.03 cost
    1.748 -> 1.766 cm."""
    slide_frames: NonNegative = 0.75
    """A seed must be in front of the nearest prediction within the distance the image
    turns in this share of the frame's rotation since the last frame: in fast rotation
    rolling shutters and sensor timing misalign the warp (``motion.warp_slack_px``)."""
    seeds_in_view: bool = True
    """A seed counts only where its point, moved into some keyframe, lands inside that
    keyframe's image: a pixel in front of a surface a keyframe saw only through parallax
    (near geometry coming in at the image border) is no evidence of motion. Over ten
    start frames the pasted crowd on fr1/rpy's first 200 went 3.74 -> 3.58 cm mean, 16 ->
    10 frames lost (``docs/decisions/2026-12-22-motion-masks.md``). False keeps the test
    of every seed against the nearest prediction only."""
    min_region_share: Share = 0.002
    """Connected regions smaller than this share of the frame are dropped."""
    grow_steps: Count = 40
    """Pixels (at the detection's resolution) a region grows over continuous depth."""
    weak_ratio: Share = 0.35
    """Growth goes only over pixels in front by this share of the threshold (or that no
    keyframe predicts): hysteresis, so a false seed cannot spread over a static surface."""
    edge_ratio: Positive = 0.04
    """Relative depth jump that stops the growth (a depth edge)."""
    stride: AtLeastOne = 2
    """Detection runs on every stride-th pixel (the mask is upsampled)."""
    max_retracks: Count = 1
    """Times a frame is tracked again without what motion found."""
    retrack_share: Share = 0.005
    """Track again only when motion adds at least this share of the frame. 0.01 and 0.02
    were measured (fewer retracks on the static synthetic loop) and dropped: the crowd
    from 600 went 2.27 -> 3.53 cm ATE with either, the crowd on the first 200 3.31 ->
    3.41 / 3.70."""


@dataclass
class SlamConfig:
    """``nid slam``."""

    use_masks: bool = True
    """Exclude pixels under the refined dynamic mask (and the motion masks) from
    tracking, mapping and the map; false is the static baseline that trusts every pixel."""
    seed: Count = 0
    threads: Count = 0
    """CPU threads (``--threads``); 0 = what this process may use (its CPU affinity,
    cgroup quota and ``OMP_NUM_THREADS``; see :mod:`nidtools.threads`). With two or
    more, mapping runs in a process of its own beside tracking."""
    checkpoint_every: AtLeastOne = 50
    """Write ckpt.pt every this many frames (and at the end)."""
    pace: Literal["offline", "realtime"] = "offline"
    """``offline``: every frame, each tracked and mapped for as long as it takes (a run
    reproduces bit for bit). ``realtime``: the frames come as the sensor delivered them
    (their timestamps, from when the first frame is tracked and its map built): tracking
    takes the newest frame delivered once it is free and drops those in between, and
    mapping does what it can beside it: a frame's round is dropped while an earlier one
    still runs (or, on one thread, when tracking is late), a keyframe's never. Such a run
    depends on the machine's speed; ``log.jsonl`` (each frame's ``skipped`` and
    ``map_dropped``, the ``run`` record's ``dropped`` and ``rounds_dropped``) says what
    was dropped."""
    map: MapConfig = field(default_factory=MapConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    keyframes: KeyframeConfig = field(default_factory=KeyframeConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    bundle: BundleConfig = field(default_factory=BundleConfig)
    inpainting: InpaintConfig = field(default_factory=InpaintConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)


@dataclass
class VizConfig:
    """Rerun recordings (``nid slam --record``, ``nid view``)."""

    image_scale: Annotated[float, In("(0, 1]")] = 0.5
    """Images are recorded at this share of their size (a 640x480 run: 320x240)."""
    jpeg_quality: Annotated[int, In("[1, 100]")] = 85
    """Colour images are stored as JPEG of this quality (depth and masks losslessly)."""
    map_every: AtLeastOne = 10
    """Every this many frames the map's points (the keyframes' static depth at their
    current poses) are recorded."""
    map_points: AtLeastOne = 40000
    """At most this many map points per recording step."""


@dataclass
class MeshConfig:
    """``nid extract-mesh``."""

    voxel_m: Positive = 0.02
    """Marching-cubes resolution."""
    level: Annotated[float, In("(0, 1)")] = 0.5
    """Occupancy level of the surface."""
    cull: Literal["frustum", "visible", "none"] = "visible"
    """``frustum``: keep faces inside some tracked camera's view (up to max_depth_m);
    ``visible``: also not hidden behind the surface a keyframe measured there."""
    max_depth_m: Positive = 6.0
    visibility_margin_m: NonNegative = 0.05
    chunk: AtLeastOne = 262144
    """Points per decoder query, to bound memory."""
    threads: Count = 0
    """CPU threads (``--threads``); 0 = what this process may use."""


# -------------------------------------------------------------------------- evaluate
@dataclass
class EvaluateConfig:
    """How ``nid evaluate`` compares trajectories and meshes. Every convention is a key
    here and is written into the JSON output (see :mod:`nidtools.evaluate`)."""

    format: Literal["auto", "tum", "kitti", "replica"] = "auto"
    """Trajectory files: ``tum`` (``timestamp tx ty tz qx qy qz qw``), ``kitti`` (a
    row-major 3x4 matrix per line), ``replica`` (a row-major 4x4 per line, NICE-SLAM's
    ``traj.txt``); ``auto`` tells them apart by the number of values per line."""
    match: Literal["auto", "time", "index"] = "auto"
    """Pairing of estimate and ground-truth poses: ``time``, nearest timestamp within
    ``max_diff_s`` (evo's rule); ``index``, the i-th with the i-th (NICE-SLAM/Co-SLAM);
    ``auto``, by time when both files have timestamps (TUM format), else by index."""
    max_diff_s: NonNegative = 0.02
    """Largest timestamp difference of a pair, inclusive (the TUM tools use 0.02 s;
    evo's default is 0.01 s)."""
    offset_s: float = 0.0
    """Added to the estimate's timestamps before matching (evo's ``--t_offset``)."""
    align: Literal["se3", "sim3", "origin", "none"] = "se3"
    """Alignment of the estimate before the errors: ``se3`` (Umeyama/Horn: rotation and
    translation), ``sim3`` (and scale, for monocular methods), ``origin`` (first poses
    made equal, evo's ``--align_origin``), ``none``. RPE uses the same aligned estimate
    (only a scale changes it)."""
    align_first: AtLeastOne | None = None
    """Fit the ``se3``/``sim3`` alignment on the first N matched poses only (evo's
    ``--n_to_align``); ``None`` fits on all."""
    delta: Positive = 1.0
    """RPE: step between the two poses of a pair, in ``delta_unit``."""
    delta_unit: Literal["f", "s"] = "f"
    """RPE step unit: ``f``, matched frames (evo); ``s``, seconds (TUM's
    ``evaluate_rpe.py --fixed_delta``; ``delta: 1``, ``s`` is the papers' RPE per second)."""
    pairs: Literal["auto", "consecutive", "all"] = "auto"
    """RPE pairs: ``consecutive`` (0-d, d-2d, ...: evo's default), ``all`` (a pair starts
    at every pose: evo's ``--all_pairs``, TUM's rule); ``auto``: consecutive for ``f``,
    all for ``s``."""
    body_rotation: Literal["auto", "fit", "none"] = "auto"
    """A constant rotation between the ground truth's body frame and the camera (a
    motion-capture marker frame: Bonn RGB-D Dynamic's is 174 degrees off the optical
    frame), fitted from the two trajectories' motions and removed from the ground
    truth's orientations before the errors: ``fit`` always, ``auto`` when it is 30
    degrees or more and halves the median rotation ATE (a tracker's own error is no
    constant rotation of its camera; drifting trackers fit 10-19 degrees), ``none``
    never (evo's behaviour). Positions are untouched, so the translation ATE never
    changes; the rotation ATE, the RPE and the drift then compare like frames."""
    motion_window: AtLeastOne = 10
    """Matched frames per window of the motion ratios (estimated over true rotation and
    translation, :mod:`nidtools.evaluate.motion_scale`): 10 frames, a third of a second
    at 30 Hz, long enough that a window's motion stands above its noise."""
    min_match_ratio: Share = 0.9
    """Warn when a smaller share of the estimate's poses found a ground-truth pose."""
    samples: AtLeastOne = 200000
    """Points sampled uniformly (by area) on each mesh surface (NICE-SLAM: 200,000)."""
    seed: Count = 0
    """Seed of the surface sampling."""
    completion_threshold_m: Positive = 0.05
    """Completion ratio: share of ground-truth samples closer than this to the
    reconstruction's samples (NICE-SLAM: 5 cm)."""
    cull: bool = True
    """With ground-truth poses (``--gt-traj``), measure only the reconstruction's faces
    that some ground-truth camera sees. Intrinsics come from ``--frames-file``, else from
    ``dataset.intrinsics`` or ``dataset.camera``."""
    cull_rule: Literal["any", "all"] = "any"
    """A face is seen when ``any`` of its vertices (NICE-SLAM's rule) or ``all`` of them
    project into a frustum."""
    cull_near_m: NonNegative = 0.0
    """Near plane of the culling frusta: depth must exceed it."""
    cull_far_m: Positive | None = None
    """Far plane of the culling frusta; ``None``: unbounded."""
    cull_stride: AtLeastOne = 1
    """Cull with every n-th ground-truth pose."""
    depth_l1_views: Count = 0
    """Depth L1: render depth of both meshes at this many ground-truth views, evenly
    spaced along ``--gt-traj``, at the intrinsics' resolution; 0 skips it."""


# ----------------------------------------------------------------------------- root
@dataclass
class Config:
    """The whole resolved configuration; each stage reads its own section."""

    schema_version: int = CONFIG_SCHEMA_VERSION
    presets: list[str] = field(default_factory=list)
    """The presets and files this config was built from, in order (informational)."""
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    synth: SynthConfig = field(default_factory=SynthConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    viz: VizConfig = field(default_factory=VizConfig)


# ------------------------------------------------------------------ typed conversion
def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Annotated:
        base, *meta = typing.get_args(tp)
        ranges = [str(m) for m in meta if isinstance(m, In)]
        return _type_name(base) + (f" in {ranges[0]}" if ranges else "")
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is list:
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it (ints to floats...)."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin is Annotated:
        base, *meta = typing.get_args(tp)
        value = _convert(value, base, where)
        for m in meta:
            if isinstance(m, In | Registered):
                m.check(value, where)
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        if errors and all("out of range" in e for e in errors):
            raise ConfigError(errors[0])
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {_shown(value)}")
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(
                f"{where}: {_shown(value)} is not one of {', '.join(repr(c) for c in choices)}"
            )
        return value
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if isinstance(value, tuple):
            value = list(value)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {_shown(value)}")
        return [_convert(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {_shown(value)}")
        return from_dict(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_shown(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {_shown(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {_shown(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {_shown(value)}")
        return value
    raise TypeError(f"unsupported config annotation {tp!r} at {where}")  # a bug, not input


def _open_field(cls: type) -> str | None:
    """The field an open section (:attr:`MapConfig.open_section`) keeps its other keys in."""
    if not getattr(cls, "open_section", False):
        return None
    return next((f.name for f in dataclasses.fields(cls) if f.metadata.get("open")), None)


def from_dict(cls: type, data: dict, where: str = "") -> Any:
    """Build dataclass ``cls`` from nested plain data, refusing unknown keys (an open
    section keeps them for its kind to check, see :class:`MapConfig`)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    open_key = _open_field(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("open")}
    kwargs: dict[str, Any] = {}
    rest: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{where}.{key}" if where else str(key)
        if key not in fields:
            if open_key is not None:
                rest[str(key)] = copy.deepcopy(value)
                continue
            close = difflib.get_close_matches(str(key), fields, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(
                f"unknown config key {path!r}{hint}; known here: {', '.join(sorted(fields))}"
            )
        kwargs[key] = _convert(value, hints[key], path)
    if open_key is not None:
        kwargs[open_key] = rest
    missing = [
        n
        for n, f in fields.items()
        if n not in kwargs
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{where or 'config'}: missing required key(s) {', '.join(missing)}")
    return cls(**kwargs)


def to_dict(config: Any) -> dict:
    """Plain nested data of a config dataclass (lists, dicts, scalars); an open section's
    other keys sit in the section itself, as in YAML."""
    return _plain(config)


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        extra: dict[str, Any] = {}
        for f in dataclasses.fields(value):
            if f.metadata.get("open"):
                extra = getattr(value, f.name)
            else:
                out[f.name] = _plain(getattr(value, f.name))
        out.update(copy.deepcopy(extra))
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return copy.deepcopy(value)


def config_to_yaml(config: Config) -> str:
    return yaml.safe_dump(to_dict(config), sort_keys=False)


def config_from_yaml(text: str) -> Config:
    """Parse a stored resolved config (the inverse of :func:`config_to_yaml`)."""
    data = yaml.safe_load(text) or {}
    version = data.get("schema_version", CONFIG_SCHEMA_VERSION)
    if version > CONFIG_SCHEMA_VERSION:
        raise ConfigError(
            f"config schema version {version} is newer than this nidtools supports "
            f"({CONFIG_SCHEMA_VERSION}); upgrade nidtools"
        )
    return from_dict(Config, data)


# --------------------------------------------------------------------------- layers
def _presets_dir():
    """The shipped presets: package data ``nidtools.presets`` when installed, else the
    source checkout's ``configs/`` (running from a clone without installing)."""
    try:
        return resources.files("nidtools.presets")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[1] / "configs"


def preset_names() -> list[str]:
    """Names of the presets shipped in ``configs/``."""
    return sorted(
        p.name[: -len(".yaml")] for p in _presets_dir().iterdir() if p.name.endswith(".yaml")
    )


class _StrictYamlError(yaml.YAMLError):
    def __init__(self, message: str, line: int):
        super().__init__(message)
        self.message, self.line = message, line


class _StrictLoader(yaml.SafeLoader):
    """YAML for configs: no aliases (``*name`` repeats a node, and nested repeats grow
    without bound: a "billion laughs" file) and no key given twice in a mapping (YAML
    keeps the last, silently)."""

    def compose_node(self, parent, index):  # type: ignore[no-untyped-def]
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise _StrictYamlError(
                f"uses a YAML alias (*{event.anchor}); configs take plain values",
                event.start_mark.line + 1,
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):  # type: ignore[no-untyped-def]
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise _StrictYamlError(
                    f"gives the key {_shown(key)} twice", key_node.start_mark.line + 1
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


def _load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_StrictLoader)  # a SafeLoader: no arbitrary objects


def _read_layer(spec: str) -> dict:
    """YAML mapping of a preset name or a file path."""
    path = Path(spec)
    preset = _presets_dir() / f"{spec}.yaml"
    # A file wins over a preset of its name; a folder never does (a folder called `tum`
    # beside the dataset must not hide the tum preset).
    if path.is_file():
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"cannot read config file {spec}: {exc.strerror}") from None
    elif path.suffix in (".yaml", ".yml"):
        raise ConfigError(f"config file {spec} does not exist")
    elif preset.is_file() and path.name == spec:
        text = preset.read_text()
    else:
        raise ConfigError(
            f"{spec!r} is neither a config file nor a preset (presets: {', '.join(preset_names())})"
        )
    try:
        data = _load_yaml(text)
    except _StrictYamlError as exc:
        raise ConfigError(f"config {spec} {exc.message} (line {exc.line})") from None
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        at = f" at line {line + 1}" if line is not None else ""
        raise ConfigError(f"config {spec} is not valid YAML{at}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config {spec} must be a mapping of sections, got {type(data).__name__}")
    data.pop("schema_version", None)
    data.pop("presets", None)
    return data


def parse_override(item: str) -> tuple[list[str], Any]:
    """``'a.b.c=value'`` -> (['a', 'b', 'c'], parsed value)."""
    if "=" not in item:
        raise ConfigError(f"override {item!r} is not of the form section.key=value")
    key, raw = item.split("=", 1)
    keys = [k for k in key.strip().split(".") if k]
    if not keys:
        raise ConfigError(f"override {item!r} has an empty key")
    try:
        value = _load_yaml(raw) if raw.strip() else ""
    except _StrictYamlError as exc:
        raise ConfigError(f"override {_shown(item)} {exc.message}") from None
    except yaml.YAMLError:
        value = raw
    return keys, value


def _merge(base: dict, layer: dict) -> dict:
    out = dict(base)
    for key, value in layer.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _set_path(data: dict, keys: list[str], value: Any) -> dict:
    layer: dict = {}
    node = layer
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return _merge(data, layer)


def resolve_config(
    config_specs: list[str] | tuple[str, ...] = (),
    flags: dict[str, Any] | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    base: Config | None = None,
) -> Config:
    """Resolve defaults <- presets/files <- command flags <- ``--set`` overrides.

    Args:
        base: start from this config instead of the defaults (e.g. the one a
            checkpoint stores, when resuming).
        config_specs: preset names or YAML paths, applied in order.
        flags: ``{"section.key": value}`` from the command's own options; ``None``
            values (option not given) are skipped.
        overrides: ``"section.key=value"`` strings.

    Raises:
        ConfigError: a file is missing or malformed, a key is unknown, a value has
            the wrong type.
    """
    data = to_dict(base if base is not None else Config())
    for spec in config_specs:
        data = _merge(data, _read_layer(spec))
    for key, value in (flags or {}).items():
        if value is not None:
            data = _set_path(data, key.split("."), value)
    for item in overrides:
        keys, value = parse_override(item)
        data = _set_path(data, keys, value)
    data["presets"] = (list(base.presets) if base is not None else []) + list(config_specs)
    data["schema_version"] = CONFIG_SCHEMA_VERSION
    return from_dict(Config, data)


# ------------------------------------------------------------- for the CLI's --help
def field_info(key: str) -> tuple[Any, Any]:
    """(type hint, dataclass default) of a dotted config key, e.g. ``"mesh.voxel_m"``:
    the one source the CLI takes its choices and shown defaults from."""
    cls: Any = Config
    parts = key.split(".")
    for i, name in enumerate(parts):
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if name not in fields:
            raise KeyError(f"no config key {'.'.join(parts[: i + 1])}")
        f, tp = fields[name], hints[name]
        if i < len(parts) - 1:
            cls = tp
            continue
        if f.default is not dataclasses.MISSING:
            return tp, f.default
        assert f.default_factory is not dataclasses.MISSING  # every config field has a default
        return tp, f.default_factory()
    raise KeyError(key)


@functools.cache
def _preset_layers() -> dict[str, dict]:
    """Every shipped preset's YAML mapping, read once per process."""
    return {name: _read_layer(name) for name in preset_names()}


def preset_values(key: str) -> dict[str, Any]:
    """{preset name: value} of the shipped presets that set ``key``."""
    out = {}
    for name, layer in _preset_layers().items():
        data: Any = layer
        for part in key.split("."):
            data = data.get(part) if isinstance(data, dict) else None
        if data is not None:
            out[name] = data
    return out
