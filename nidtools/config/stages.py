"""The config sections of the stages other than slam: dataset, preprocess, synth, mesh,
viz, evaluate."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal

from nidtools.config.fields import (
    AtLeastOne,
    Count,
    In,
    NonNegative,
    Positive,
    Registered,
    Share,
)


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
    """gzip level of the frames artifact (0-9); 1 is fast and already compact (colour
    with PNG's Up predictor, depth in the sensor's units: 0.7 MB a 640x480 frame, 1.1-1.3x
    a real recording's PNGs). An image deflate saves under 10% of is stored as it is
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


@dataclass
class ExportConfig:
    """``nid export``: a run as a training set for a splatting or NeRF trainer."""

    format: Literal["nerfstudio", "colmap"] = "nerfstudio"
    """``nerfstudio``: ``transforms.json``; ``colmap``: a text model in ``sparse/0``."""
    frames: Literal["keyframes", "every", "all"] = "keyframes"
    """Which tracked frames: the keyframes, every ``every_n``-th, or all; frames whose
    track was lost and not recovered never."""
    every_n: AtLeastOne = 10
    images: Literal["original", "inpainted"] = "original"
    """``inpainted``: inpainting's repairs (``nid slam --save-inpainted``), the trainer
    told to ignore only what it could not fill; ``original``: every masked pixel."""
    min_filled_share: Annotated[float, In("[0, 1]")] = 0.99
    """``inpainted``: a dynamic region (an 8-connected part of the mask: a person) is
    shown repaired only when inpainting filled at least this share of it; otherwise
    its original pixels are exported and all of it is ignored, since a half-removed
    person's remnant makes a trainer (and the segmenter) see a person in the fill. On
    the Bonn crowd part's keyframes, the YOLO model found people in 3.4% (worst image
    9.9%) of the pixels a trainer learns from when every filled pixel was shown, 0.18%
    (2.4%) at 0.95, 0.017% (0.15%) at 0.99 (``docs/export.md``)."""
    points: bool = True
    """Points from the exported frames' static depth, for splat initialisation."""
    point_stride: AtLeastOne = 8
    """Every n-th pixel of each frame, in both directions."""
    point_voxel_m: Positive = 0.02
    """At most one point per voxel of this size."""
    threads: Count = 0
    """Threads writing the images (0: the CPUs this process may use)."""
