"""LiDAR odometry: KISS-ICP through its Python API, one sweep at a time.

The loop is ``kiss_icp.kiss_icp.KissICP.register_frame`` with the changes that
decimated surveys need (sweeps up to 2 s apart while a sweep itself lasts 0.1 s):

* the constant-velocity prediction is scaled by the actual time step, so uneven
  gaps between sweeps do not break it;
* deskewing uses the motion over the *sweep's own duration* (KISS-ICP assumes the
  sweep spans the whole gap to the previous one).

As in KISS-ICP, a sweep is deskewed to the time of its last point (its *reference
time*) and its pose is the pose at that time. (Referencing it to the first point
instead feeds a deskew error back into the next prediction with the opposite sign,
which oscillates at 10 Hz.) The pipeline moves the poses to ``Sweep.time`` once the
trajectory is known (:func:`to_sweep_times`).

Everything else -- preprocessing (range limits), voxelisation, adaptive threshold,
point-to-map ICP, the local voxel map -- is KISS-ICP's own code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitemap.registration import se3
from sitemap.registration.config import OdometryConfig
from sitemap.types import Sweep


def kiss_config(cfg: OdometryConfig, min_range: float, max_range: float):  # noqa: ANN201 - KISSConfig is imported lazily
    """The ``KISSConfig`` for our settings (KISS-ICP's voxel rule when unset)."""
    from kiss_icp.config import KISSConfig

    kc = KISSConfig()
    kc.data.min_range = float(min_range)
    kc.data.max_range = float(max_range)
    kc.data.deskew = bool(cfg.deskew)
    kc.mapping.voxel_size = float(cfg.voxel_size if cfg.voxel_size is not None else max_range / 100.0)
    kc.mapping.max_points_per_voxel = cfg.max_points_per_voxel
    kc.adaptive_threshold.initial_threshold = cfg.initial_threshold
    kc.adaptive_threshold.min_motion_th = cfg.min_motion_th
    kc.registration.max_num_iterations = cfg.max_num_iterations
    kc.registration.convergence_criterion = cfg.convergence_criterion
    kc.registration.max_num_threads = cfg.max_num_threads
    return kc


def deskew(preprocessor, sweep: Sweep, motion: np.ndarray | None, dt: float | None, enabled: bool = True) -> np.ndarray:  # noqa: ANN001
    """Range-filtered points of ``sweep`` in the sensor frame at ``sweep.time``.

    ``motion`` is the sensor's motion (body frame, 4x4) over ``dt`` seconds around
    this sweep. KISS-ICP's preprocessor normalises per-point times to [0, 1] over
    the sweep and moves every point to the frame of the last one with
    exp((s - 1) * log(M)); we hand it M = the motion over the sweep's own time span
    and then move the result from the last point's time back to the sweep time.
    Used by the mapping pass, with the final trajectory's motion.
    """
    empty = np.empty(0, dtype=np.float64)
    times = sweep.times
    if not enabled or motion is None or not dt or dt <= 0.0 or times is None or times.shape[0] != sweep.points.shape[0] or sweep.points.shape[0] == 0:
        return preprocessor.preprocess(sweep.points, empty, np.eye(4))
    t0, t1 = float(times.min()), float(times.max())
    if t1 - t0 <= 1e-6:
        pts = preprocessor.preprocess(sweep.points, empty, np.eye(4))
    else:
        pts = preprocessor.preprocess(sweep.points, times.astype(np.float64), se3.scale(motion, (t1 - t0) / dt))
    if abs(t1) > 1e-9:
        pts = se3.apply(se3.scale(motion, t1 / dt), pts)
    return pts


class RangeKeeper:
    """Deskewing that also says which of a sweep's points survive, so their intensities
    and times can follow them into the map. KISS-ICP's preprocessor deskews, then keeps
    points with ``min_range < |p| < max_range`` (tested on the deskewed point) and
    returns only those. Here a preprocessor without limits does the same deskew and the
    same test is applied to its output, which gives the identical points and their index."""

    def __init__(self, kiss_config) -> None:  # noqa: ANN001 - KISSConfig, imported lazily
        from kiss_icp.preprocess import Preprocessor

        self.min_range, self.max_range = float(kiss_config.data.min_range), float(kiss_config.data.max_range)
        # -1 and 1e30: every point passes, so output row k is input row k.
        self.unlimited = Preprocessor(max_range=1e30, min_range=-1.0, deskew=kiss_config.data.deskew, max_num_threads=kiss_config.registration.max_num_threads)

    def deskew(self, sweep: Sweep, motion: np.ndarray | None, dt: float | None, enabled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(points as :func:`deskew` returns them, boolean index of the kept input points)."""
        empty = np.empty(0, dtype=np.float64)
        times = sweep.times
        plain = not enabled or motion is None or not dt or dt <= 0.0 or times is None or times.shape[0] != sweep.points.shape[0] or sweep.points.shape[0] == 0
        t0, t1 = (0.0, 0.0) if plain else (float(times.min()), float(times.max()))
        if plain or t1 - t0 <= 1e-6:
            pts = self.unlimited.preprocess(sweep.points, empty, np.eye(4)) if sweep.points.shape[0] else np.empty((0, 3))
        else:
            pts = self.unlimited.preprocess(sweep.points, times.astype(np.float64), se3.scale(motion, (t1 - t0) / dt))
        r = np.linalg.norm(pts, axis=1) if len(pts) else np.empty(0)
        keep = (r < self.max_range) & (r > self.min_range)
        pts = pts[keep]
        if not plain and abs(t1) > 1e-9:
            pts = se3.apply(se3.scale(motion, t1 / dt), pts)
        return pts, keep


def reference_offset(sweep: Sweep, enabled: bool = True) -> float:
    """Seconds from ``sweep.time`` to the time its deskewed cloud refers to (its last point's)."""
    if not enabled or sweep.times is None or sweep.times.shape[0] != sweep.points.shape[0] or sweep.times.shape[0] == 0:
        return 0.0
    return max(float(sweep.times.max()), 0.0)


def sweep_span(sweep: Sweep, enabled: bool = True) -> float:
    """Seconds from the sweep's first point to its last (0 without per-point times or deskewing)."""
    if reference_offset(sweep, enabled) <= 0.0:
        return 0.0
    return float(np.ptp(sweep.times))


def to_sweep_times(ref_times: np.ndarray, poses: np.ndarray, sweep_times: np.ndarray) -> np.ndarray:
    """Poses at the sweep times from poses at the reference times (constant velocity over each step)."""
    out = np.array(poses, dtype=np.float64, copy=True)
    n = len(ref_times)
    for i in range(n):
        back = ref_times[i] - sweep_times[i]
        if back <= 0.0 or n < 2:
            continue
        a, b = (i - 1, i) if i > 0 else (0, 1)
        dt = ref_times[b] - ref_times[a]
        if dt > 0:
            out[i] = poses[i] @ se3.scale(se3.inv(poses[a]) @ poses[b], -back / dt)
    return out


@dataclass
class OdometryStep:
    pose: np.ndarray
    """Sensor pose at ``time`` in the odometry frame (the first sweep's, at its reference time)."""
    points: np.ndarray
    """Deskewed, range-filtered points in the sensor frame at ``time``."""
    time: float = 0.0
    """The reference time: the sweep time plus :func:`reference_offset`."""
    reseeded: bool = False
    """ICP was restarted from GPS-informed guesses (see ``Odometry.register``)."""


class Odometry:
    """KISS-ICP odometry over sweeps that may be unevenly spaced in time."""

    def __init__(self, cfg: OdometryConfig, min_range: float, max_range: float) -> None:
        from kiss_icp.kiss_icp import KissICP

        self.cfg = cfg
        self.kiss = KissICP(kiss_config(cfg, min_range, max_range))
        self._prev_time: float | None = None
        self._prev_dt: float | None = None
        self._guided_registration = None

    def _predicted_delta(self, time: float) -> tuple[np.ndarray, float | None]:
        if self._prev_time is None:
            return np.eye(4), None
        dt = time - self._prev_time
        if not self._prev_dt:
            return np.eye(4), dt
        return se3.scale(self.kiss.last_delta, dt / self._prev_dt), dt

    def predicted_pose(self, sweep: Sweep) -> np.ndarray:
        """KISS-ICP's constant-velocity guess of the pose at ``sweep``'s reference time (time-scaled)."""
        delta, _ = self._predicted_delta(sweep.time + reference_offset(sweep, self.cfg.deskew))
        return self.kiss.last_pose @ delta

    @property
    def last_pose(self) -> np.ndarray:
        return np.asarray(self.kiss.last_pose, dtype=np.float64)

    def register(
        self, sweep: Sweep, gps_step: tuple[float, float] | None = None, guess: np.ndarray | None = None, threshold: float | None = None
    ) -> OdometryStep | None:
        """Register one sweep; None (state unchanged) if too few points remain.

        ``gps_step`` = (distance, tolerance): how far GPS says the sensor moved since
        the previous sweep. When ICP's step disagrees by more than the tolerance (no
        motion prior yet on the first step, or a decimated survey's sweeps too far
        apart for the constant-velocity guess), ICP is restarted from guesses at the
        GPS distance -- along the predicted direction and around the horizon -- and
        the result that agrees best with GPS is kept. Only the distance is used: the
        odometry frame's heading relative to ENU is not known yet.

        ``guess``: the initial pose (odometry frame, reference time) to start ICP from
        instead of the constant-velocity prediction, e.g. from GPS (see
        ``odometry_pass.GpsGuess``); its motion from the last pose also deskews the sweep.
        ``threshold``: ICP's correspondence scale for this step (m) in place of KISS-ICP's
        adaptive one, which only learns from steps whose guess was off by more than
        ``min_motion_th`` and so stays at the constant-velocity guesses' decimetres.
        """
        k = self.kiss
        t_ref = sweep.time + reference_offset(sweep, self.cfg.deskew)
        delta, dt = self._predicted_delta(t_ref)
        if guess is not None and self._prev_time is not None:
            delta = se3.inv(k.last_pose) @ guess
        frame = self.deskewed(sweep, delta, dt)
        if frame.shape[0] < self.cfg.min_points:
            return None
        source, frame_downsample = k.voxelize(frame)
        sigma = k.adaptive_threshold.get_threshold()
        if threshold is not None:
            sigma = min(sigma, threshold)

        registration = k.registration
        if threshold is not None:
            registration = self._guided()

        def icp(guess: np.ndarray) -> np.ndarray:
            return registration.align_points_to_map(
                points=source,
                voxel_map=k.local_map,
                initial_guess=guess,
                max_correspondance_distance=3.0 * sigma,
                kernel=sigma,
            )

        initial_guess = k.last_pose @ delta
        new_pose = icp(initial_guess)
        reseeded = False
        if gps_step is not None and not k.local_map.empty():
            dist, tol = gps_step

            def mismatch(pose: np.ndarray) -> float:
                return abs(float(np.linalg.norm((se3.inv(k.last_pose) @ pose)[:3, 3])) - dist)

            if mismatch(new_pose) > tol:
                best, best_guess = new_pose, initial_guess
                for g in self._seeds(delta, dist):
                    guess = k.last_pose @ g
                    pose = icp(guess)
                    if mismatch(pose) < mismatch(best):
                        best, best_guess = pose, guess
                # Only a restart that agrees with GPS replaces ICP's own answer.
                if mismatch(best) <= tol:
                    new_pose, initial_guess, reseeded = best, best_guess, True
        k.adaptive_threshold.update_model_deviation(se3.inv(initial_guess) @ new_pose)
        k.local_map.update(frame_downsample, new_pose)
        k.last_delta = se3.inv(k.last_pose) @ new_pose
        k.last_pose = new_pose
        self._prev_dt = dt
        self._prev_time = t_ref
        return OdometryStep(pose=np.asarray(new_pose, dtype=np.float64), points=frame, time=t_ref, reseeded=reseeded)

    def deskewed(self, sweep: Sweep, motion: np.ndarray, dt: float | None) -> np.ndarray:
        """``sweep``'s range-filtered points in the sensor frame at its reference time, deskewed
        with ``motion`` (the sensor's over the ``dt`` seconds before that time)."""
        pre = self.kiss.preprocessor
        span = sweep_span(sweep, self.cfg.deskew)
        if dt and span > 1e-6:
            # KISS-ICP's preprocessor: points to the last point's frame with the motion over the sweep.
            return pre.preprocess(sweep.points, sweep.times.astype(np.float64), se3.scale(motion, span / dt))
        return pre.preprocess(sweep.points, np.empty(0, dtype=np.float64), np.eye(4))

    def _guided(self):  # noqa: ANN202 - kiss_icp Registration
        """KISS-ICP's registration with the looser convergence test of GPS-guided steps."""
        if self._guided_registration is None:
            from kiss_icp.registration import Registration

            c = self.cfg
            self._guided_registration = Registration(c.max_num_iterations, c.gps_guess_convergence, c.max_num_threads)
        return self._guided_registration

    @staticmethod
    def _seeds(delta: np.ndarray, dist: float, n_dirs: int = 8) -> list[np.ndarray]:
        """Relative-motion guesses of length ``dist``: the predicted direction, then n_dirs headings."""
        seeds = []
        t = delta[:3, 3]
        if np.linalg.norm(t) > 1e-3:
            g = delta.copy()
            g[:3, 3] = t / np.linalg.norm(t) * dist
            seeds.append(g)
        for a in np.linspace(0.0, 2.0 * np.pi, n_dirs, endpoint=False):
            g = delta.copy()
            g[:3, 3] = dist * np.array([np.cos(a), np.sin(a), 0.0])
            seeds.append(g)
        return seeds
