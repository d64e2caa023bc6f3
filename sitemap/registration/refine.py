"""GICP between consecutive keyframe sweeps of a decimated survey: the graph's odometry steps.

KISS-ICP registers each sweep point-to-point against its voxel map; on sparse sweeps 1-2 m
apart its step is off by centimetres and a tenth of a degree (the rings on the ground move
with the sensor and pull the points). Generalized ICP (open3d; plane to plane, from each
point's neighbourhood covariance) of a keyframe's deskewed sweep against the previous
keyframe's, started from KISS-ICP's step, is several times closer to the true motion (see
bench/register.md). A refinement that fits poorly or moves far from KISS-ICP's step is a
false match and is dropped.

On consecutive 10 Hz sweeps the keyframes (about 0.3 s apart) are refined too, with the
deskew iterated: KISS-ICP deskews a sweep with its previous 0.1 s step, which on these
sweeps is off by several centimetres (point-to-point ICP on ground rings, bench/register.md),
and the smeared sweep then biases the step that deskews the next one. From the simulator's
per-point truth, GICP on truly deskewed 10 Hz sweeps is good to 2 mm; on KISS-ICP's deskew
to 5 cm. So the sweep is deskewed again with the refined step (the motion over the 0.3 s
keyframe step scaled to the sweep's 0.1 s: a step error enters the deskew at a third, so the
iteration contracts) and GICP is run again, until the deskew moves by under
``deskew_tolerance_m``. On decimated sweeps (1-2 s apart) the first step already meets it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sitemap.registration import se3
from sitemap.registration.config import RefineConfig


class StepRefiner:
    """Keeps the previous keyframe's cloud; ``add`` returns the refined step to the new one."""

    def __init__(self, cfg: RefineConfig) -> None:
        self.cfg = cfg
        self._prev = None  # (open3d cloud, odometry pose, time, its re-deskew or None, deskewed by a refined step)
        self._last_time: float | None = None
        self.tried = 0
        self.kept = 0
        self.deskews = 0
        self._step: tuple[np.ndarray, float] | None = None  # the last refined step and its duration
        """Clouds deskewed again with a refined step (``redeskew``)."""

    def _cloud(self, points: np.ndarray):  # noqa: ANN202 - open3d PointCloud
        import open3d as o3d

        pc = o3d.geometry.PointCloud()
        pc.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64))
        pc = pc.voxel_down_sample(self.cfg.voxel_m)
        pc.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(self.cfg.neighbors))
        return pc

    def add(
        self, pose: np.ndarray, points: np.ndarray, time: float, redeskew: Callable[[np.ndarray, float], np.ndarray] | None = None, span: float = 0.0
    ) -> np.ndarray | None:
        """The keyframe at ``pose`` (odometry frame) with its deskewed ``points`` (sensor frame):
        its pose in the previous keyframe's frame from GICP, or None (not refined).

        ``redeskew(step, dt)``: the sweep's points deskewed again, given its motion ``step``
        over ``dt`` seconds before ``time``; ``span``: the sweep's own duration (s). Without
        them (no per-point times) the points are refined as given."""
        c = self.cfg
        prev = self._prev
        if not c.enabled:
            return None
        last, self._last_time = self._last_time, time
        if last is not None and time - last < c.min_interval_s:
            self._prev = self._step = None  # steps too short to refine: no cloud kept
            return None
        cur = self._cloud(points)
        self._prev = (cur, pose, time, redeskew, False)
        if prev is None:
            return None
        self.tried += 1
        dt = time - prev[2]
        for init in self._guesses(se3.inv(prev[1]) @ pose, dt):
            T = self._refine(prev, cur, init, dt, redeskew, span)
            if T is not None:
                self._step = (T, dt)
                self.kept += 1
                return T
        self._step = None
        return None

    def _guesses(self, kiss_step: np.ndarray, dt: float) -> list[np.ndarray]:
        """GICP's starts: on short steps the previous refined step at constant velocity first (the
        vehicle's motion is smooth over 0.3 s; KISS-ICP's 10 Hz steps are off by up to decimetres
        on a turn, bench/register.md), then KISS-ICP's step (GPS-guided on decimated surveys),
        then no motion."""
        cv = []
        if self._step is not None and self._step[1] > 0 and dt > 0:
            cv.append(se3.scale(self._step[0], dt / self._step[1]))
        if dt <= self.cfg.constant_velocity_max_s:
            return [*cv, kiss_step, np.eye(4)]
        return [kiss_step, *cv]

    def _refine(self, prev, cur, init: np.ndarray, dt: float, redeskew, span: float) -> np.ndarray | None:  # noqa: ANN001
        """GICP from ``init`` with the deskew iterated (``add``); None for a false match."""
        c = self.cfg
        target = prev[0]
        T = init
        n = max(1, c.deskew_iterations)
        for it in range(n):
            res = self._gicp(cur, target, T)
            moved = se3.inv(T) @ np.asarray(res.transformation, dtype=np.float64)
            T = np.asarray(res.transformation, dtype=np.float64)
            # How far the new step moves the deskew: its change over the sweep's share of the step.
            shift = (np.linalg.norm(moved[:3, 3]) + np.radians(se3.angle_deg(moved)) * c.deskew_lever_m) * span / dt if dt > 0 else 0.0
            if redeskew is None or shift < c.deskew_tolerance_m or it + 1 == n or not self._within(init, T, res):
                break
            self.deskews += 1
            cur = self._cloud(redeskew(T, dt))
            if prev[3] is not None and not prev[4]:
                # The previous keyframe was deskewed by KISS-ICP only (the first one, or after a
                # failed step): the same velocity for it, as over one constant-velocity step.
                target = self._cloud(prev[3](T, dt))
                self.deskews += 1
        if not self._within(init, T, res):
            return None
        self._prev = (cur, self._prev[1], self._prev[2], redeskew, redeskew is not None)
        return T

    def _gicp(self, source, target, init: np.ndarray):  # noqa: ANN001, ANN202 - open3d
        import open3d as o3d

        reg = o3d.pipelines.registration
        return reg.registration_generalized_icp(
            source,
            target,
            self.cfg.max_correspondence_m,
            init,
            reg.TransformationEstimationForGeneralizedICP(),
            reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=self.cfg.max_iterations),
        )

    def _within(self, init: np.ndarray, T: np.ndarray, res) -> bool:  # noqa: ANN001 - open3d RegistrationResult
        c = self.cfg
        corr = se3.inv(init) @ T
        return res.fitness >= c.min_fitness and np.linalg.norm(corr[:3, 3]) <= c.max_correction_m and se3.angle_deg(corr) <= c.max_correction_deg


def chain(kf_odom: np.ndarray, refined: list[np.ndarray | None]) -> np.ndarray:
    """Keyframe poses chained from the refined steps (KISS-ICP's where a step has none)."""
    if not refined or all(r is None for r in refined):
        return kf_odom
    out = np.empty_like(kf_odom)
    out[0] = kf_odom[0]
    for k in range(1, len(kf_odom)):
        rel = refined[k] if k < len(refined) and refined[k] is not None else se3.inv(kf_odom[k - 1]) @ kf_odom[k]
        out[k] = out[k - 1] @ rel
    return out
