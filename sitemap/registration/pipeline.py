"""``register(survey, config)``: sweeps + GPS -> georeferenced trajectory and map.

1. odometry: KISS-ICP over the streamed sweeps; keeps a pose a sweep, the keyframe
   indices and a downsampled submap every few metres (nothing else stays in memory);
2. graph: keyframe poses in ENU with odometry, GPS-at-the-antenna and (robust)
   loop-closure factors, outliers rejected;
3. poses of all sweeps: the odometry between keyframes, corrected to meet the
   optimised keyframes at both ends;
4. mapping: a second pass over the sweeps, deskewed with the final trajectory,
   into a running voxel map; statistical outlier removal; ECEF.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sitemap.errors import SitemapError
from sitemap.georef import LocalFrame
from sitemap.io.survey import Survey, check_time_overlap
from sitemap.registration import se3
from sitemap.registration.config import RegisterConfig
from sitemap.registration.gps import GpsMeasurements, align, anchor_frame, fix_residuals, interpolate, measurements, outages, spikes, to_keyframes
from sitemap.registration.graph import KeyframeGraph, odometry_breaks, solve
from sitemap.registration.loops import Submap, close_loops
from sitemap.registration.mapping import VoxelMap, remove_outliers
from sitemap.registration.odometry import Odometry, RangeKeeper, reference_offset, to_sweep_times
from sitemap.registration.sweepcache import SweepCache
from sitemap.types import Sweep, Trajectory

ProgressFn = Callable[[str, int, int], None]
"""``progress(task, done, total)``; tasks: "odometry", "graph", "loops", "mapping"."""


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


@dataclass
class OdometryRun:
    """What the first pass keeps: a pose a used sweep, keyframes, loop submaps (no clouds)."""

    times: np.ndarray
    """Reference time of each used sweep (its last point's time: what its pose refers to)."""
    poses: np.ndarray
    """N x 4 x 4 sensor poses at ``times`` in the odometry frame."""
    sweep_times: np.ndarray
    """``Sweep.time`` of each used sweep."""
    indices: np.ndarray
    """Survey index of each used sweep."""
    keyframes: np.ndarray
    submaps: list[Submap]
    dropped: list[dict[str, str]]
    path_m: float
    reseeded: int = 0
    gps_guided: int = 0
    """Sweeps whose ICP started from the GPS displacement (``GpsGuess``)."""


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


def _no_progress(task: str, done: int, total: int) -> None:
    pass


def register(survey: Survey, config: RegisterConfig | None = None, progress: ProgressFn | None = None) -> RegistrationResult:
    """Register ``survey``; SitemapError for bad input."""

    cfg = config or RegisterConfig()
    progress = progress or _no_progress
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
        vm = map_pass(survey, odo, run, poses, cfg, progress, cache)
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

    report = _report(survey, cfg, geo, run, n_voxels, len(map_ecef), timings)
    return RegistrationResult(traj, traj_enu, frame, map_ecef, report, intensity, gps_time)


def georeference(
    survey: Survey,
    run: OdometryRun,
    frame: LocalFrame,
    meas: GpsMeasurements,
    cfg: RegisterConfig,
    progress: ProgressFn = _no_progress,
    timings: dict[str, float] | None = None,
) -> Georeferenced:
    """The factor graph over the odometry keyframes: GPS (outliers rejected), then loop closures."""
    timings = {} if timings is None else timings
    t1 = time.perf_counter()
    progress("graph", 0, 1)
    lever = np.asarray(survey.config.lever_arm, dtype=np.float64)
    kf = run.keyframes
    kf_odom = run.poses[kf]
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
    graph = KeyframeGraph(kf_odom, cfg.graph, lever, atts, loop_sigma=(cfg.loops.sigma_m, float(np.radians(cfg.loops.sigma_deg))))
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
    return Georeferenced(frame, meas, graph, X, poses, active, rounds, breaks, attempts)


def odometry_pass(
    survey: Survey,
    odo: Odometry,
    cfg: RegisterConfig,
    progress: ProgressFn = _no_progress,
    meas: GpsMeasurements | None = None,
    cache: SweepCache | None = None,
) -> OdometryRun:
    """First pass: KISS-ICP over the streamed sweeps (GPS, when given, only to reseed failed steps).

    ``cache``: the used sweeps the mapping pass will read (every ``mapping.sweep_step``-th) go there.
    """

    n = len(survey)
    limit = cfg.max_bad_fraction * n
    kcfg, lcfg = cfg.keyframes, cfg.loops
    times: list[float] = []
    sweep_times: list[float] = []
    poses: list[np.ndarray] = []
    indices: list[int] = []
    keyframes: list[int] = []
    submaps: list[Submap] = []
    dropped: list[dict[str, str]] = []
    path = 0.0
    last_submap_path = -np.inf
    pending: _PendingSubmap | None = None
    seed_fixes = ~spikes(meas) if meas is not None else None
    prev_gps: tuple[np.ndarray, np.ndarray] | None = None
    reseeded = 0
    guide = GpsGuess(cfg.odometry, np.asarray(survey.config.lever_arm, dtype=np.float64))
    guided = 0
    for sweep in survey.sweeps():
        gps_step = None
        gps_now = None
        guess = None
        if (cfg.odometry.gps_seed or cfg.odometry.gps_guess) and meas is not None:
            t_ref = sweep.time + reference_offset(sweep, cfg.odometry.deskew)
            enu, sig, ok, _ = interpolate(meas, seed_fixes, np.array([t_ref]), cfg.gps.max_gap_s)
            if ok[0]:
                gps_now = (enu[0], sig[0])
                if prev_gps is not None and cfg.odometry.gps_seed:
                    tol = cfg.graph.break_threshold_m + 3.0 * float(np.linalg.norm(np.hypot(sig[0], prev_gps[1])))
                    gps_step = (float(np.linalg.norm(enu[0] - prev_gps[0])), tol)
                if prev_gps is not None and cfg.odometry.gps_guess and times:
                    guess = guide.guess(odo, sweep, t_ref - times[-1], prev_gps, gps_now)
        step = odo.register(sweep, gps_step, guess, cfg.odometry.gps_guess_threshold_m if guess is not None else None)
        if step is None:
            dropped.append(
                {
                    "source": sweep.source,
                    "reason": f"fewer than {cfg.odometry.min_points} points within {survey.config.min_range_m:g}-{survey.config.max_range_m:g} m",
                }
            )
        else:
            i = len(times)
            if i:
                path += float(np.linalg.norm(step.pose[:3, 3] - poses[-1][:3, 3]))
            prev_gps = gps_now
            reseeded += int(step.reseeded)
            guided += int(guess is not None)
            if gps_now is not None:
                guide.add(step.pose, gps_now)
            if cache is not None and sweep.index % cfg.mapping.sweep_step == 0:
                cache.put(sweep)
            times.append(step.time)
            sweep_times.append(sweep.time)
            poses.append(step.pose)
            indices.append(sweep.index)
            new_kf = i == 0
            if not new_kf:
                rel = se3.inv(poses[keyframes[-1]]) @ step.pose
                new_kf = (
                    np.linalg.norm(rel[:3, 3]) >= kcfg.distance_m
                    or se3.angle_deg(rel) >= kcfg.angle_deg
                    or step.time - times[keyframes[-1]] >= kcfg.max_interval_s
                )
            if pending is not None:
                pending.add(step.pose, step.points, path)
                if pending.full(path):
                    submaps.append(pending.submap())
                    pending = None
            if new_kf:
                keyframes.append(i)
                if cfg.loops.enabled and pending is None and path - last_submap_path >= lcfg.submap_spacing_m:
                    pending = _PendingSubmap(len(keyframes) - 1, step.time, path, step.pose, lcfg)
                    pending.add(step.pose, step.points, path)
                    last_submap_path = path
        bad = len(survey.skipped) + len(dropped)
        if bad > limit:
            _too_many_bad(survey, dropped, n, cfg.max_bad_fraction)
        progress("odometry", sweep.index + 1, n)
    progress("odometry", n, n)
    if len(survey.skipped) + len(dropped) > limit:  # (corrupt sweeps at the very end)
        _too_many_bad(survey, dropped, n, cfg.max_bad_fraction)
    if pending is not None and pending.count > 1:
        submaps.append(pending.submap())
    if len(times) < 2:
        raise SitemapError(f"fewer than 2 usable sweeps ({len(times)} of {n})", survey.source)
    if keyframes[-1] != len(times) - 1:
        keyframes.append(len(times) - 1)
    return OdometryRun(
        np.array(times), np.stack(poses), np.array(sweep_times), np.array(indices), np.array(keyframes), submaps, dropped, path, reseeded, guided
    )


class GpsGuess:
    """ICP's initial guess from GPS for sweeps far apart in time.

    The constant-velocity guess is off by decimetres over a 1-2 s gap (the vehicle turns and
    changes speed). GPS knows the displacement to a few centimetres; its direction in the
    odometry frame comes from a rigid fit (``gps.align``) of the recent odometry antenna
    track to the fixes. The guess keeps the constant-velocity rotation and moves the antenna
    by the GPS displacement.
    """

    def __init__(self, cfg, lever_arm: np.ndarray) -> None:  # noqa: ANN001 - OdometryConfig
        self.cfg = cfg
        self.lever = lever_arm
        self.ant: list[np.ndarray] = []
        self.enu: list[np.ndarray] = []
        self.sig: list[np.ndarray] = []
        self._R: np.ndarray | None = None

    def add(self, pose: np.ndarray, gps: tuple[np.ndarray, np.ndarray]) -> None:
        w = self.cfg.gps_guess_window
        self.ant = [*self.ant[1 - w :], se3.apply(pose, self.lever[None])[0]]
        self.enu = [*self.enu[1 - w :], gps[0]]
        self.sig = [*self.sig[1 - w :], gps[1]]
        self._R = None

    def rotation(self) -> np.ndarray | None:
        """ENU -> odometry rotation of the recent track (None until it spans a metre)."""
        if self._R is None and len(self.ant) >= 2:
            enu = np.stack(self.enu)
            if np.ptp(enu[:, :2], axis=0).max() >= 1.0:
                self._R = align(np.stack(self.ant), enu, np.stack(self.sig))[:3, :3].T
        return self._R

    def guess(self, odo: Odometry, sweep, dt: float, prev: tuple[np.ndarray, np.ndarray], now: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:  # noqa: ANN001
        """The initial pose for ``sweep`` (odometry frame), or None to keep the constant-velocity one."""
        c = self.cfg
        if dt < c.gps_guess_min_dt_s or max(float(prev[1][:2].max()), float(now[1][:2].max())) > c.gps_guess_max_sigma_m:
            return None
        R = self.rotation()
        if R is None:
            return None
        last = odo.last_pose
        g = odo.predicted_pose(sweep)
        ant_last = last[:3, :3] @ self.lever + last[:3, 3]
        g[:3, 3] = ant_last + R @ (now[0] - prev[0]) - g[:3, :3] @ self.lever
        return g


class _PendingSubmap:
    """A loop-closure submap being gathered: sweeps placed in the keyframe's frame by odometry."""

    def __init__(self, keyframe: int, time: float, path: float, pose: np.ndarray, cfg) -> None:  # noqa: ANN001
        self.keyframe, self.time, self.path, self.cfg = keyframe, time, path, cfg
        self.inv = se3.inv(pose)
        self.parts: list[np.ndarray] = []
        self.count = 0

    def add(self, pose: np.ndarray, points: np.ndarray, path: float) -> None:
        from kiss_icp.voxelization import voxel_down_sample

        self.parts.append(voxel_down_sample(se3.apply(self.inv @ pose, points), self.cfg.submap_voxel_m))
        self.count += 1

    def full(self, path: float) -> bool:
        return path - self.path >= self.cfg.submap_length_m or self.count >= self.cfg.submap_max_sweeps

    def submap(self) -> Submap:
        from kiss_icp.voxelization import voxel_down_sample

        pts = voxel_down_sample(np.concatenate(self.parts), self.cfg.submap_voxel_m).astype(np.float32)
        return Submap(self.keyframe, self.time, self.path, pts)


def _too_many_bad(survey: Survey, dropped: list[dict[str, str]], n: int, frac: float) -> None:
    bad = [(s, r) for s, r in survey.skipped] + [(d["source"], d["reason"]) for d in dropped]
    src, reason = bad[0]
    raise SitemapError(
        f"{len(bad)} of {n} sweeps are corrupt or empty (more than max_bad_fraction {frac:g}); first: {src}: {reason}",
        survey.source,
    )


def map_pass(
    survey: Survey,
    odo: Odometry,
    run: OdometryRun,
    enu_poses: np.ndarray,
    cfg: RegisterConfig,
    progress: ProgressFn = _no_progress,
    cache: SweepCache | None = None,
) -> VoxelMap:
    """Second pass: deskew each sweep with the final trajectory, into the running voxel map.

    ``enu_poses``: the pose of every used sweep at its ``Sweep.time``. Sweeps come from
    ``cache`` when given (the first pass stored them), else are read again. Returns the
    voxel map (ENU).
    """
    row_of = {int(idx): r for r, idx in enumerate(run.indices)}
    # Intensity and GPS time of every return ride along (their voxel means go into map.laz).
    vm = VoxelMap(cfg.mapping.voxel_m, cfg.mapping.chunk_points, attributes=2)
    keeper = RangeKeeper(odo.kiss.config)
    offset = survey.config.time_offset_s
    n = len(survey)
    m = len(run.times)
    sweeps = cache.sweeps() if cache is not None else survey.sweeps(step=cfg.mapping.sweep_step)
    for sweep in sweeps:
        r = row_of.get(int(sweep.index))
        if r is not None:
            a, b = (r, r + 1) if r + 1 < m else (r - 1, r)
            motion = se3.inv(enu_poses[a]) @ enu_poses[b]
            pts, kept = keeper.deskew(sweep, motion, float(run.sweep_times[b] - run.sweep_times[a]), cfg.odometry.deskew)
            vm.add(se3.apply(enu_poses[r], pts), _point_values(sweep, kept, offset))
        progress("mapping", sweep.index + 1, n)
    progress("mapping", n, n)
    vm.flush()
    return vm


def _point_values(sweep: Sweep, kept: np.ndarray, time_offset_s: float) -> np.ndarray:
    """N x 2 (intensity, GPS-clock time) of the sweep's kept points; NaN intensity when it has none."""
    n = int(kept.sum())
    inten = sweep.intensity[kept] if sweep.intensity is not None and sweep.intensity.shape[0] == kept.shape[0] else np.full(n, np.nan)
    timed = sweep.times is not None and sweep.times.shape[0] == kept.shape[0]
    t = sweep.time + (sweep.times[kept] if timed else np.zeros(n))
    return np.column_stack([inten, t - time_offset_s])


def filtered_map(vm: VoxelMap, cfg: RegisterConfig) -> tuple[np.ndarray, np.ndarray]:
    """The voxel map's centroids without statistical outliers (N x 3 ENU) and the mask
    of the voxels kept (for their per-voxel means)."""
    m = cfg.mapping
    cells = vm.cells(m.outlier_grid_m) if m.outlier_grid_m is not None else None
    cent = vm.centroids()
    keep = remove_outliers(cent, m.outlier_neighbors, m.outlier_std_ratio, weights=vm.counts, cells=cells)
    del cells
    # cent is the N x 3 view of 3 x N rows: gather whole rows (a strided row gather is slow)
    return cent.T[:, keep].T, keep


def _stats(res: np.ndarray) -> dict[str, Any]:
    if len(res) == 0:
        return {"n": 0}
    return {
        "n": int(len(res)),
        "rmse_enu": np.sqrt(np.mean(res**2, axis=0)).round(4).tolist(),
        "max_abs_enu": np.abs(res).max(axis=0).round(4).tolist(),
        "rmse_3d": round(float(np.sqrt(np.mean(np.sum(res**2, axis=1)))), 4),
    }


def _report(
    survey: Survey, cfg: RegisterConfig, geo: Georeferenced, run: OdometryRun, n_voxels: int, n_points: int, timings: dict[str, float]
) -> dict[str, Any]:
    frame, meas, active, graph, attempts, breaks, rounds = geo.frame, geo.meas, geo.active, geo.graph, geo.attempts, geo.breaks, geo.rounds
    enu_poses = geo.poses
    span = (float(run.times[0]), float(run.times[-1]))  # reference times (GPS is matched to these)
    res = fix_residuals(meas, run.times, enu_poses, graph.lever_arm)
    inside = np.isfinite(res).all(axis=1)
    used = inside & active
    rejected = np.flatnonzero(inside & ~active)
    gps = survey.gps
    return {
        "survey": str(survey.source),
        "sweeps": {
            "total": len(survey),
            "read": len(survey) - len(survey.skipped),
            "used": len(run.times),
            "dropped": len(survey.skipped) + len(run.dropped),
            "dropped_detail": [{"source": s, "reason": r} for s, r in survey.skipped] + run.dropped,
            "time_span": (float(run.sweep_times[0]), float(run.sweep_times[-1])),
        },
        "odometry_reseeded_from_gps": run.reseeded,
        "odometry_gps_guided": run.gps_guided,
        "keyframes": int(len(run.keyframes)),
        "keyframes_with_gps": len(graph.gps),
        "path_length_m": round(run.path_m, 3),
        "local_frame": {"lat": frame.lat, "lon": frame.lon, "h": frame.h},
        "gps": {
            "fixes": len(gps),
            "usable": len(meas),
            "in_sweep_span": int(inside.sum()),
            "used": int(used.sum()),
            "used_by_quality": {name: int(np.sum(meas.fix[used] == q)) for name, q in (("fixed", 4), ("float", 2), ("single", 1))},
            "rejected_outliers": {
                "count": int(len(rejected)),
                "rows": meas.rows[rejected].tolist(),
                "times": [round(float(t), 6) for t in meas.time[rejected]],
                "residual_m": np.linalg.norm(res[rejected], axis=1).round(3).tolist(),
            },
            "outages_bridged": [
                {"start": round(a, 3), "end": round(b, 3), "duration_s": round(b - a, 3)} for a, b in outages(meas.time[used], *span, cfg.gps.outage_min_s)
            ],
            "residuals_used": _stats(res[used]),
            "rejection_rounds": rounds,
        },
        "odometry_breaks": [
            {
                "time_from": round(float(run.times[run.keyframes[k]]), 3),
                "time_to": round(float(run.times[run.keyframes[k + 1]]), 3),
                "gps_mismatch_m": round(m, 3),
            }
            for k, m in breaks
        ],
        "loops": {
            "submaps": len(run.submaps),
            "candidates_tried": len(attempts),
            "accepted": len(graph.loops),
            "closures": [
                {"i": lc.i, "j": lc.j, "time_i": round(lc.time_i, 3), "time_j": round(lc.time_j, 3), "fitness": round(lc.fitness, 4), "rmse": round(lc.rmse, 4)}
                for lc in graph.loops
            ],
            "rejected": [
                {
                    "i": a.i,
                    "j": a.j,
                    "fitness": round(a.fitness, 4),
                    "rmse": round(a.rmse, 4),
                    "correction_m": round(a.correction_m, 3),
                    "correction_deg": round(a.correction_deg, 3),
                }
                for a in attempts
                if not a.accepted
            ],
        },
        "map": {"voxel_m": cfg.mapping.voxel_m, "voxels": n_voxels, "points": n_points, "removed_as_outliers": n_voxels - n_points},
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
        "config": {"register": cfg.model_dump(mode="json"), "survey": survey.config.model_dump(mode="json")},
    }
