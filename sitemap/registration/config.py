"""RegisterConfig: every knob of ``sitemap register`` with its default.

The YAML section ``register:`` maps onto this model one to one (see
docs/registration.md). Odometry defaults are KISS-ICP's own; graph noise
defaults are what a survey-grade RTK receiver and KISS-ICP deliver on a
construction site.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class OdometryConfig(_Section):
    """KISS-ICP (``kiss_icp.config.KISSConfig``); range limits come from the survey."""

    voxel_size: float | None = Field(None, gt=0.0)
    """Local-map voxel (m); None: KISS-ICP's rule, max range / 100."""
    max_points_per_voxel: int = Field(20, ge=1)
    initial_threshold: float = Field(2.0, gt=0.0)
    min_motion_th: float = Field(0.1, ge=0.0)
    max_num_iterations: int = Field(500, ge=1)
    convergence_criterion: float = Field(1e-4, gt=0.0)
    max_num_threads: int = Field(0, ge=0)
    """0: all cores."""
    deskew: bool = True
    """Motion-compensate sweeps that carry per-point times."""
    min_step_s: float = Field(0.25, ge=0.0)
    """A sweep less than this after the last one KISS-ICP registered (10 Hz sweeps: two of every
    three) skips it: its pose is interpolated between the registered sweeps around it (then
    corrected with them by the graph) and it still goes into the map. On 10 Hz sweeps KISS-ICP's
    steps are off by centimetres (bench/register.md) and the GICP-refined keyframes every 0.3 s
    carry the trajectory, so its work on the sweeps between was only cost. 0: every sweep."""
    min_points: int = Field(100, ge=1)
    """A sweep with fewer points inside the range limits is dropped."""
    gps_seed: bool = True
    """Seed ICP's initial guess from GPS once the odometry-to-ENU alignment is known
    (helps decimated surveys, where the constant-velocity guess can be far off)."""
    gps_guess: bool = True
    """Start ICP from the GPS displacement (rotated into the odometry frame by a rigid fit of
    the recent antenna track to GPS) instead of the constant-velocity guess, on steps at least
    ``gps_guess_min_dt_s`` long between fixes no worse than ``gps_guess_max_sigma_m``."""
    gps_guess_min_dt_s: float = Field(0.5, ge=0.0)
    """Shorter steps (10 Hz sweeps) keep the constant-velocity guess: over 0.1 s it is good to
    millimetres, better than two RTK fixes' difference."""
    gps_guess_max_sigma_m: float = Field(0.05, gt=0.0)
    gps_guess_threshold_m: float = Field(0.3, gt=0.0)
    """ICP's correspondence scale on a GPS-guided step (KISS-ICP's kernel; correspondences up
    to 3x): the guess is good to centimetres in position, a few tenths of a degree in rotation."""
    gps_guess_convergence: float = Field(1e-3, gt=0.0)
    """ICP's convergence test on a GPS-guided step (KISS-ICP's default 1e-4 elsewhere): ICP's
    last iterations move a decimated sweep by millimetres that the graph's GPS factors
    outweigh anyway, and they are most of its time."""
    gps_guess_window: int = Field(20, ge=2)
    """Sweeps in the rigid fit (the recent track: odometry drift makes a long one bend)."""


class RefineConfig(_Section):
    """GICP of each keyframe sweep against the previous one on decimated surveys (``refine``):
    the graph's odometry steps."""

    enabled: bool = True
    min_interval_s: float = Field(0.0, ge=0.0)
    """Only steps at least this long (0: every keyframe step, 10 Hz ones too)."""
    deskew_iterations: int = Field(4, ge=1)
    """GICP runs a step at most, the sweep deskewed again with each result (1: KISS-ICP's deskew only)."""
    deskew_tolerance_m: float = Field(0.002, gt=0.0)
    """Stop when the new step moves the deskew by less than this over the sweep."""
    constant_velocity_max_s: float = Field(0.5, ge=0.0)
    """Steps up to this long start GICP from the previous refined step (constant velocity) before
    KISS-ICP's; longer ones (decimated) from KISS-ICP's, GPS-guided."""
    deskew_lever_m: float = Field(10.0, gt=0.0)
    """Range at which a rotation change counts in that test (a typical point's)."""
    voxel_m: float = Field(0.3, gt=0.0)
    neighbors: int = Field(20, ge=3)
    """Points in each point's covariance (GICP's local plane)."""
    max_correspondence_m: float = Field(0.9, gt=0.0)
    max_iterations: int = Field(50, ge=1)
    min_fitness: float = Field(0.5, gt=0.0, le=1.0)
    max_correction_m: float = Field(0.5, gt=0.0)
    max_correction_deg: float = Field(2.0, gt=0.0)
    """A refinement this far from KISS-ICP's step is a false match: KISS-ICP's is kept."""
    sigma_m: float = Field(0.004, gt=0.0)
    sigma_per_m: float = Field(0.002, ge=0.0)
    sigma_deg: float = Field(0.01, gt=0.0)
    sigma_deg_per_m: float = Field(0.02, ge=0.0)
    """The graph's std of a refined step (as ``graph.odom_sigma_*``): GICP's steps between
    sweeps 1.5 m apart are good to about 0.5 cm and 0.06 degrees on the simulator (the
    benchmark's decimated survey, bench/register.md); a rotation std of 0.04 degrees a 1.5 m
    step there gives the best trajectory (ATE 1.53 cm against 1.68 cm at 0.065 degrees)."""


class KeyframeConfig(_Section):
    """A new graph node every ``distance_m`` of travel or ``angle_deg`` of rotation."""

    distance_m: float = Field(0.5, gt=0.0)
    angle_deg: float = Field(5.0, gt=0.0)
    max_interval_s: float = Field(0.3, gt=0.0)
    """...or at the latest after this long. Sweeps of a decimated survey (0.5 s and more
    apart) are therefore all keyframes: each gets its own GPS factor instead of inheriting
    the odometry's error between keyframes; a 10 Hz survey gets one every 3 sweeps at most."""


class GpsConfig(_Section):
    """GPS factor noise: per-axis std (E, N, U) from the receiver, floored by fix quality."""

    default_std_fixed: tuple[float, float, float] = (0.02, 0.02, 0.04)
    default_std_float: tuple[float, float, float] = (0.3, 0.3, 0.5)
    default_std_single: tuple[float, float, float] = (3.0, 3.0, 5.0)
    """Used when a fix reports no std (or NaN)."""
    floor_fixed_m: float = Field(0.01, gt=0.0)
    floor_float_m: float = Field(0.1, gt=0.0)
    floor_single_m: float = Field(1.0, gt=0.0)
    """Lower bound on every axis' std: a zero std must not make the graph singular,
    and a receiver's own std is optimistic (single >> float >> fixed)."""
    max_gap_s: float = Field(1.0, gt=0.0)
    """GPS is interpolated to a keyframe only between fixes at most this far apart."""
    outage_min_s: float = Field(1.0, gt=0.0)
    """A gap between usable fixes longer than this is reported as an outage."""
    use_single: bool = True
    """Use single-point (fix 1) positions at all (weighted by their large std)."""
    factors: Literal["per_fix", "per_keyframe"] = "per_fix"
    """per_fix: one graph factor a fixed-RTK fix, its antenna interpolated (cubic) from the
    keyframes around it (every fix counts; assumes the fixes' errors independent, as a
    receiver's std does), where keyframes are two or more fix intervals apart (decimated surveys) or
    ``calibration`` estimates something; per_keyframe: GPS interpolated to each keyframe
    time, one factor a keyframe (always so for denser keyframes)."""


class CalibrationConfig(_Section):
    """The lever arm and the GPS time offset as graph variables (``per_fix`` GPS factors only).

    Each is kept fixed at the value from ``survey.yaml`` (default) or estimated around it with
    a Gaussian prior of the given std (how well it was measured). Without an IMU both are weakly
    observable: a forward lever-arm error, a time offset (times the speed) and a body-frame shift
    of the sensor track all move the antenna along the track, which the odometry barely resists;
    the vertical lever arm is not observable at all (it is the map's height). Estimating them
    recovers part of a wrong value and costs accuracy when the value is right (bench/register.md)."""

    estimate_lever_arm: bool = False
    lever_arm_sigma_m: float = Field(0.05, gt=0.0)
    estimate_time_offset: bool = False
    time_offset_sigma_s: float = Field(0.05, gt=0.0)


class GraphConfig(_Section):
    """The GTSAM factor graph and its optimisation."""

    odom_sigma_m: float = Field(0.01, gt=0.0)
    odom_sigma_per_m: float = Field(0.005, ge=0.0)
    """Translation std of an odometry between-factor: a + b * distance travelled."""
    odom_sigma_deg: float = Field(0.05, gt=0.0)
    odom_sigma_deg_per_m: float = Field(0.01, ge=0.0)
    warmup_m: float = Field(6.0, ge=0.0)
    warmup_scale: float = Field(4.0, ge=1.0)
    """Odometry std x warmup_scale over the first warmup_m of path: until KISS-ICP's local map
    has filled, its steps are several times less accurate (seen on sparse, decimated sweeps)."""
    odom_noise_rounds: int = Field(3, ge=0)
    """Rounds of scaling the odometry noise to the residuals (0: keep the values above)."""
    max_odom_scale: float = Field(20.0, ge=1.0)
    odom_robust_k: float | None = Field(3.0, gt=0.0)
    """Huber loss on odometry factors (whitened units; None: plain Gaussian). A failed ICP
    step (a decimated survey's first sweeps, a featureless stretch) then yields to GPS
    instead of dragging good fixes into the outlier set."""
    break_threshold_m: float = Field(0.25, gt=0.0)
    """An odometry step whose displacement GPS contradicts by more than this (+ 3 GPS sigma) is
    a failed ICP: it gets ``break_sigma_m`` / ``break_sigma_deg`` and GPS bridges it."""
    break_sigma_m: float = Field(2.0, gt=0.0)
    break_sigma_deg: float = Field(5.0, gt=0.0)
    robust: Literal["huber", "cauchy", "none"] = "huber"
    """Robust loss on GPS factors ("none" only to show what it buys)."""
    robust_k: float = Field(1.345, gt=0.0)
    """Loss parameter in whitened units (Huber's 95 %-efficiency value)."""
    reject_outliers: bool = True
    outlier_threshold: float = Field(5.0, gt=0.0)
    """A fix whose whitened residual norm exceeds this is an outlier: dropped, then re-optimised."""
    interpolation_sigma_per_s: float = Field(0.02, ge=0.0)
    """Added (in quadrature) to a fix's std when testing it against the trajectory, times the
    gap between the sweeps around it: poses between sparse sweeps are interpolated."""
    max_rounds: int = Field(4, ge=1)
    """Rejection rounds at most."""
    straight_level_sigma_deg: float = Field(0.5, gt=0.0)
    """On a track too straight for GPS to fix the roll about it (a short 10 Hz survey), the first
    keyframe's tilt keeps the level start (``gps.align``: the odometry frame's z up) to this std
    instead of the 10 degrees of the gauge prior: GPS cannot tell the roll there (bench/register.md)."""
    optimizer: Literal["lm", "isam2"] = "lm"
    max_iterations: int = Field(100, ge=1)


class LoopConfig(_Section):
    """Loop closures: ICP between keyframe submaps of places visited twice."""

    enabled: bool = True
    submap_voxel_m: float = Field(0.25, gt=0.0)
    """Keyframe submaps kept for loop closure are downsampled to this voxel."""
    submap_spacing_m: float = Field(3.0, gt=0.0)
    """Start a submap every this many metres of path (bounds memory)."""
    submap_length_m: float = Field(3.0, gt=0.0)
    submap_max_sweeps: int = Field(10, ge=1)
    """A submap gathers the sweeps from its keyframe on, over this much path or this many
    sweeps, placed by the odometry (denser than one sweep, so ICP matches surfaces, not rings)."""
    search_radius_m: float = Field(6.0, gt=0.0)
    min_path_m: float = Field(30.0, gt=0.0)
    """Only pairs this far apart along the path (so not consecutive keyframes)."""
    min_time_s: float = Field(20.0, ge=0.0)
    max_correspondence_m: float = Field(0.6, gt=0.0)
    min_fitness: float = Field(0.5, gt=0.0, le=1.0)
    max_rmse_m: float = Field(0.2, gt=0.0)
    """Inlier RMSE limit; point spacing in the submaps bounds it from below (about 0.8 x submap_voxel_m)."""
    max_correction_m: float = Field(2.0, gt=0.0)
    max_correction_deg: float = Field(5.0, gt=0.0)
    """An ICP result this far from the graph's guess is rejected as a false match."""
    sigma_m: float = Field(0.03, gt=0.0)
    sigma_deg: float = Field(0.1, gt=0.0)
    max_closures: int = Field(200, ge=0)
    min_separation_m: float = Field(4.0, ge=0.0)
    """Accepted closures are at least this far apart along the path (no redundant ones)."""


class MappingConfig(_Section):
    """Map aggregation (second pass over the sweeps)."""

    voxel_m: float = Field(0.05, gt=0.0)
    """Output point spacing: one point (the centroid) a voxel."""
    outlier_neighbors: int = Field(12, ge=1)
    outlier_std_ratio: float = Field(2.0, gt=0.0)
    """open3d statistical outlier removal; ``outlier_neighbors`` 1 disables it."""
    outlier_grid_m: float | None = Field(0.1, gt=0.0)
    """Run the outlier removal on the centroids of this coarser grid (under half as many
    points: open3d's cost is its k-d tree) and drop the voxels of the cells it drops;
    None: on the map's voxels themselves."""
    cache_sweeps: bool = True
    """Keep the first pass's sweeps in a temporary file for the mapping pass instead of
    reading (decoding) them again; 16 bytes a point on disk, none in memory."""
    chunk_points: int = Field(2_000_000, ge=10_000)
    """Points buffered before they are merged into the running voxel map."""
    sweep_step: int = Field(1, ge=1)
    """Use every n-th sweep for the map (all sweeps still get a pose)."""


class RegisterConfig(_Section):
    """``sitemap register``: odometry -> factor graph (GPS, loops) -> map."""

    odometry: OdometryConfig = OdometryConfig()
    refine: RefineConfig = RefineConfig()
    keyframes: KeyframeConfig = KeyframeConfig()
    gps: GpsConfig = GpsConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    graph: GraphConfig = GraphConfig()
    loops: LoopConfig = LoopConfig()
    mapping: MappingConfig = MappingConfig()
    max_bad_fraction: float = Field(0.2, ge=0.0, le=1.0)
    """Fail when more than this fraction of sweeps is corrupt or empty."""
