"""GICP between consecutive keyframe sweeps of a decimated survey: the graph's odometry steps.

KISS-ICP registers each sweep point-to-point against its voxel map; on sparse sweeps 1-2 m
apart its step is off by centimetres and a tenth of a degree (the rings on the ground move
with the sensor and pull the points). Generalized ICP (open3d; plane to plane, from each
point's neighbourhood covariance) of a keyframe's deskewed sweep against the previous
keyframe's, started from KISS-ICP's step, is several times closer to the true motion (see
bench/register.md). On 10 Hz sweeps KISS-ICP's steps are already good and GICP would double
the stage's time, so only steps at least ``min_interval_s`` long are refined. A refinement
that fits poorly or moves far from KISS-ICP's step is a false match and is dropped.
"""

from __future__ import annotations

import numpy as np

from sitemap.registration import se3
from sitemap.registration.config import RefineConfig


class StepRefiner:
    """Keeps the previous keyframe's cloud; ``add`` returns the refined step to the new one."""

    def __init__(self, cfg: RefineConfig) -> None:
        self.cfg = cfg
        self._prev = None  # (open3d cloud, odometry pose, time)
        self._last_time: float | None = None
        self.tried = 0
        self.kept = 0

    def _cloud(self, points: np.ndarray):  # noqa: ANN202 - open3d PointCloud
        import open3d as o3d

        pc = o3d.geometry.PointCloud()
        pc.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64))
        pc = pc.voxel_down_sample(self.cfg.voxel_m)
        pc.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(self.cfg.neighbors))
        return pc

    def add(self, pose: np.ndarray, points: np.ndarray, time: float) -> np.ndarray | None:
        """The keyframe at ``pose`` (odometry frame) with its deskewed ``points`` (sensor frame):
        its pose in the previous keyframe's frame from GICP, or None (not refined)."""
        c = self.cfg
        prev = self._prev
        if not c.enabled:
            return None
        last, self._last_time = self._last_time, time
        if last is not None and time - last < c.min_interval_s:
            self._prev = None  # 10 Hz steps: not refined, no cloud kept
            return None
        import open3d as o3d

        reg = o3d.pipelines.registration
        cur = self._cloud(points)
        self._prev = (cur, pose, time)
        if prev is None:
            return None
        self.tried += 1
        init = se3.inv(prev[1]) @ pose
        res = reg.registration_generalized_icp(
            cur,
            prev[0],
            c.max_correspondence_m,
            init,
            reg.TransformationEstimationForGeneralizedICP(),
            reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=c.max_iterations),
        )
        T = np.asarray(res.transformation, dtype=np.float64)
        corr = se3.inv(init) @ T
        if res.fitness < c.min_fitness or np.linalg.norm(corr[:3, 3]) > c.max_correction_m or se3.angle_deg(corr) > c.max_correction_deg:
            return None
        self.kept += 1
        return T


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
