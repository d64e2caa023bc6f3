"""The factor graph over the odometry keyframes: GPS (outliers rejected), then loop closures."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from sitemap.errors import SitemapError
from sitemap.georef import LocalFrame
from sitemap.io.survey import Survey
from sitemap.registration import se3
from sitemap.registration.config import RegisterConfig
from sitemap.registration.fixfactor import stencils
from sitemap.registration.gps import GpsMeasurements, align, fixes_roll, to_keyframes
from sitemap.registration.graph import KeyframeGraph, odometry_breaks, solve
from sitemap.registration.loops import close_loops
from sitemap.registration.odometry_pass import OdometryRun
from sitemap.registration.progress import ProgressFn, no_progress
from sitemap.registration.refine import chain


@dataclass
class Georeferenced:
    """The factor graph's answer: keyframe and sweep poses in the local ENU frame."""

    frame: LocalFrame
    meas: GpsMeasurements
    graph: KeyframeGraph
    X: np.ndarray
    """Keyframe poses (ENU)."""
    poses: np.ndarray
    """Every used sweep's pose (ENU) at its reference time."""
    active: np.ndarray
    """Per usable fix: not an outlier."""
    rounds: int
    breaks: list[tuple[int, float]]
    attempts: list = field(default_factory=list)
    calibration: dict = field(default_factory=dict)
    """The lever arm (m) and time offset (s) the solution used; estimated or as configured."""


def georeference(
    survey: Survey,
    run: OdometryRun,
    frame: LocalFrame,
    meas: GpsMeasurements,
    cfg: RegisterConfig,
    progress: ProgressFn = no_progress,
    timings: dict[str, float] | None = None,
) -> Georeferenced:
    """The factor graph over the odometry keyframes: GPS (outliers rejected), then loop closures."""
    timings = {} if timings is None else timings
    t1 = time.perf_counter()
    progress("graph", 0, 1)
    lever = np.asarray(survey.config.lever_arm, dtype=np.float64)
    kf = run.keyframes
    kf_odom = chain(run.poses[kf], run.refined if cfg.refine.enabled else [])  # GICP's steps where refined
    active = np.ones(len(meas), bool)
    atts = to_keyframes(meas, active, run.times[kf], cfg.gps.max_gap_s)
    if len(atts) < 3:
        raise SitemapError(
            f"GPS reaches only {len(atts)} keyframes within the sweeps' times {run.times[0]:.3f}..{run.times[-1]:.3f}; at least 3 are needed to georeference",
            survey.gps.source or str(survey.source),
        )
    enu = np.stack([a.enu for a in atts])
    sig = np.stack([a.sigma for a in atts])
    extent = float(np.max(np.linalg.norm(enu[:, :2] - enu[0, :2], axis=1)))
    if extent < max(1.0, 3.0 * float(np.median(sig[:, :2]))):
        raise SitemapError(
            f"the GPS track moves only {extent:.2f} m during the sweeps: without motion the map's heading cannot be found",
            survey.gps.source or str(survey.source),
        )
    ant = np.stack([se3.apply(kf_odom[a.keyframe], lever[None])[0] for a in atts])
    A = align(ant, enu, sig)
    graph = KeyframeGraph(kf_odom, cfg.graph, lever, atts, loop_sigma=(cfg.loops.sigma_m, float(np.radians(cfg.loops.sigma_deg))), calib=cfg.calibration)
    if not fixes_roll(ant, sig):
        # A straight track: the roll about it is a free direction of the GPS factors (the lever
        # arm's share moves with a shift of the track); keep align's level start instead of noise.
        graph.level_sigma = float(np.radians(cfg.graph.straight_level_sigma_deg))
    r = cfg.refine
    if r.enabled:  # run.refined[k]: the step k-1 -> k, graph factor k-1
        graph.refined = {k - 1 for k, T in enumerate(run.refined) if T is not None and k > 0}
        graph.refine_sigmas = (r.sigma_m, r.sigma_per_m, r.sigma_deg, r.sigma_deg_per_m)
    if _per_fix(cfg, run.times[kf], meas):
        graph.meas, graph.kf_times = meas, run.times[kf]
        graph.fixes = stencils(meas, active, run.times[kf])
    breaks = odometry_breaks(kf_odom, atts, A, lever, cfg.graph)
    graph.breaks = {k for k, _ in breaks}
    X, poses, active, rounds = solve(graph, A @ kf_odom, meas, run.times, run.poses, kf, cfg, active)
    progress("graph", 1, 1)
    timings["graph"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    tried: set[tuple[int, int]] = set()
    attempts: list = []
    if cfg.loops.enabled and len(run.submaps) > 1:
        for _ in range(2):  # a second search after the first closures moved the graph
            progress("loops", 0, 1)
            left = cfg.loops.model_copy(update={"max_closures": cfg.loops.max_closures - len(graph.loops)})
            found, att = close_loops(run.submaps, X, left, tried)
            attempts += att
            if not found:
                break
            graph.loops.extend(found)
            X, poses, active, r = solve(graph, X, meas, run.times, run.poses, kf, cfg, active)
            rounds += r
        progress("loops", 1, 1)
    timings["loops"] = time.perf_counter() - t2
    calibration = {
        "lever_arm_m": [round(float(v), 4) for v in graph.lever_arm_now()],
        "lever_arm_estimated": graph.estimates_lever,
        "time_offset_s": round(float(survey.config.time_offset_s) + graph.dt_est, 4),
        "time_offset_estimated": graph.estimates_offset,
    }
    return Georeferenced(frame, meas, graph, X, poses, active, rounds, breaks, attempts, calibration)


def _per_fix(cfg: RegisterConfig, kf_times: np.ndarray, meas: GpsMeasurements) -> bool:
    """A GPS factor a fix where keyframes are at least two fix intervals apart (decimated
    surveys), or to estimate the lever arm / time offset. Denser keyframes (10 Hz sweeps, a
    keyframe every 0.3 s against fixes every 0.2 s) already take the fixes' information from
    the values interpolated to them, without the per-fix factors' cost."""
    if cfg.gps.factors != "per_fix":
        return False
    c = cfg.calibration
    if c.estimate_lever_arm or c.estimate_time_offset:
        return True
    if len(kf_times) < 2 or len(meas) < 2:
        return False
    return float(np.median(np.diff(kf_times))) >= 2.0 * float(np.median(np.diff(meas.time)))  # two or more fixes a keyframe step
