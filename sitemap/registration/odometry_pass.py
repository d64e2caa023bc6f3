"""The first pass of ``register``: KISS-ICP over the streamed sweeps.

Keeps a pose a used sweep, the keyframe indices and a downsampled loop-closure submap every
few metres (no clouds); GPS, when given, reseeds failed steps and guides ICP's initial guess
on sweeps far apart in time (``GpsGuess``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.survey import Survey
from sitemap.registration import se3
from sitemap.registration.config import RegisterConfig
from sitemap.registration.gps import GpsMeasurements, align, interpolate, spikes
from sitemap.registration.loops import Submap
from sitemap.registration.odometry import Odometry, reference_offset, sweep_span
from sitemap.registration.progress import ProgressFn, no_progress
from sitemap.registration.refine import StepRefiner
from sitemap.registration.sweepcache import SweepCache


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
    refined: list = field(default_factory=list)
    """Per keyframe: its pose in the previous keyframe's frame from GICP (``refine``), or None."""
    interpolated: int = 0
    """Sweeps KISS-ICP skipped (``odometry.min_step_s``), their poses interpolated."""


def odometry_pass(
    survey: Survey,
    odo: Odometry,
    cfg: RegisterConfig,
    progress: ProgressFn = no_progress,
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
    refiner = StepRefiner(cfg.refine)
    refined: list[np.ndarray | None] = []
    last_t: float | None = None  # reference time of the last sweep KISS-ICP registered
    between: list[int] = []  # rows of the sweeps it skipped (poses interpolated below)
    for sweep in survey.sweeps():
        t_ref = sweep.time + reference_offset(sweep, cfg.odometry.deskew)
        if last_t is not None and t_ref - last_t < cfg.odometry.min_step_s and sweep.index < n - 1:
            between.append(len(times))
            times.append(t_ref)
            sweep_times.append(sweep.time)
            poses.append(poses[-1])
            indices.append(sweep.index)
            if cache is not None and sweep.index % cfg.mapping.sweep_step == 0:
                cache.put(sweep)
            progress("odometry", sweep.index + 1, n)
            continue
        gps_step = None
        gps_now = None
        guess = None
        if (cfg.odometry.gps_seed or cfg.odometry.gps_guess) and meas is not None:
            enu, sig, ok, _ = interpolate(meas, seed_fixes, np.array([t_ref]), cfg.gps.max_gap_s)
            if ok[0]:
                gps_now = (enu[0], sig[0])
                if prev_gps is not None and cfg.odometry.gps_seed:
                    tol = cfg.graph.break_threshold_m + 3.0 * float(np.linalg.norm(np.hypot(sig[0], prev_gps[1])))
                    gps_step = (float(np.linalg.norm(enu[0] - prev_gps[0])), tol)
                if prev_gps is not None and cfg.odometry.gps_guess and last_t is not None:
                    guess = guide.guess(odo, sweep, t_ref - last_t, prev_gps, gps_now)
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
            last_t = step.time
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
                    or step.time - times[keyframes[-1]] >= kcfg.max_interval_s - 1e-6
                )
            if pending is not None:
                pending.add(step.pose, step.points, path)
                if pending.full(path):
                    submaps.append(pending.submap())
                    pending = None
            if new_kf:
                keyframes.append(i)
                refined.append(refiner.add(step.pose, step.points, step.time, _redeskew(odo, sweep), sweep_span(sweep, cfg.odometry.deskew)))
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
    if len(times) - len(between) < 2:
        raise SitemapError(f"fewer than 2 usable sweeps ({len(times) - len(between)} of {n})", survey.source)
    _interpolate_between(times, poses, between)
    if keyframes[-1] != len(times) - 1:
        keyframes.append(len(times) - 1)
        refined.append(None)
    return OdometryRun(
        np.array(times),
        np.stack(poses),
        np.array(sweep_times),
        np.array(indices),
        np.array(keyframes),
        submaps,
        dropped,
        path,
        reseeded,
        guided,
        refined,
        len(between),
    )


def _interpolate_between(times: list[float], poses: list[np.ndarray], between: list[int]) -> None:
    """Poses of the sweeps KISS-ICP skipped (``odometry.min_step_s``): on the geodesic between
    the registered sweeps around them (past the last one: its last step, extended)."""
    if not between:
        return
    skip = set(between)
    reg = [i for i in range(len(times)) if i not in skip]
    for i in between:
        j = int(np.searchsorted(reg, i))
        a, b = (reg[j - 1], reg[j]) if j < len(reg) else (reg[-2], reg[-1])
        poses[i] = se3.interpolate(poses[a], poses[b], (times[i] - times[a]) / (times[b] - times[a]))


def _redeskew(odo: Odometry, sweep):  # noqa: ANN001, ANN202 - Sweep, the refiner's callback
    """The refiner's re-deskew of ``sweep`` (None without per-point times or deskewing)."""
    if sweep_span(sweep, odo.cfg.deskew) <= 1e-6:
        return None
    return lambda motion, dt: odo.deskewed(sweep, motion, dt)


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
