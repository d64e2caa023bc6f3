"""``register(survey, config)``: sweeps + GPS -> georeferenced trajectory and map.

One module a step:

1. ``odometry_pass``: KISS-ICP over the streamed sweeps; keeps a pose a sweep, the keyframe
   indices and a downsampled submap every few metres (nothing else stays in memory);
2. ``georeference``: keyframe poses in ENU with odometry, GPS-at-the-antenna and (robust)
   loop-closure factors, outliers rejected;
3. poses of all sweeps: the odometry between keyframes, corrected to meet the
   optimised keyframes at both ends;
4. ``map_pass``: a second pass over the sweeps, deskewed with the final trajectory,
   into a running voxel map; statistical outlier removal; ECEF;
5. ``report``: register_report.json.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sitemap.georef import LocalFrame
from sitemap.io.survey import Survey, check_time_overlap
from sitemap.registration.config import RegisterConfig
from sitemap.registration.georeference import Georeferenced, georeference
from sitemap.registration.gps import anchor_frame, measurements
from sitemap.registration.map_pass import filtered_map, map_pass
from sitemap.registration.odometry import Odometry, to_sweep_times
from sitemap.registration.odometry_pass import GpsGuess, OdometryRun, odometry_pass
from sitemap.registration.progress import ProgressFn, no_progress
from sitemap.registration.report import report as make_report
from sitemap.registration.sweepcache import SweepCache
from sitemap.types import Trajectory

__all__ = [
    "Georeferenced",
    "GpsGuess",
    "OdometryRun",
    "ProgressFn",
    "RegistrationResult",
    "filtered_map",
    "georeference",
    "map_pass",
    "odometry_pass",
    "register",
]


@dataclass
class RegistrationResult:
    trajectory: Trajectory
    """Sensor pose at every used sweep, ECEF."""
    trajectory_enu: Trajectory
    frame: LocalFrame
    map_ecef: np.ndarray
    """N x 3 float64 registered, downsampled, filtered cloud in ECEF."""
    report: dict[str, Any] = field(default_factory=dict)
    map_intensity: np.ndarray | None = None
    """N float64: mean return intensity (LAS scale 0..65535; NaN where no sweep had one) of each map point's voxel."""
    map_gps_time: np.ndarray | None = None
    """N float64: mean time of each map point's returns on the GPS clock (t_lidar - time_offset_s), s."""


def register(survey: Survey, config: RegisterConfig | None = None, progress: ProgressFn | None = None) -> RegistrationResult:
    """Register ``survey``; SitemapError for bad input."""

    cfg = config or RegisterConfig()
    progress = progress or no_progress
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    check_time_overlap(survey)
    frame = anchor_frame(survey.gps)
    meas = measurements(survey.gps, frame, survey.config.time_offset_s, cfg.gps)
    odo = Odometry(cfg.odometry, survey.config.min_range_m, survey.config.max_range_m)
    with contextlib.ExitStack() as stack:
        cache = stack.enter_context(SweepCache(survey.config.min_range_m, survey.config.max_range_m)) if cfg.mapping.cache_sweeps else None
        run = odometry_pass(survey, odo, cfg, progress, meas, cache)
        timings["odometry"] = time.perf_counter() - t0

        geo = georeference(survey, run, frame, meas, cfg, progress, timings)
        poses = to_sweep_times(run.times, geo.poses, run.sweep_times)
        traj_enu = Trajectory(run.sweep_times, poses, frame="ENU")
        traj = Trajectory(run.sweep_times, frame.pose_enu_to_ecef(poses), frame="ECEF")

        t3 = time.perf_counter()
        vm = map_pass(survey, odo, run, poses, cfg, progress, cache, geo.calibration.get("time_offset_s"))
        n_voxels = len(vm)
        timings["mapping"] = time.perf_counter() - t3
    t4 = time.perf_counter()
    cent, keep = filtered_map(vm, cfg)
    intensity, gps_time = vm.means()[:, keep]
    del vm, keep
    map_ecef = frame.enu_to_ecef(cent)
    del cent
    timings["outlier_removal"] = time.perf_counter() - t4
    timings["total"] = time.perf_counter() - t0

    report = make_report(survey, cfg, geo, run, n_voxels, len(map_ecef), timings)
    return RegistrationResult(traj, traj_enu, frame, map_ecef, report, intensity, gps_time)
