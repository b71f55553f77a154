"""The ``slam`` section: the map, rendering, tracking, mapping, the graphs, keyframes,
inpainting and motion masks."""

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
