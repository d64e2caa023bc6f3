"""The GTSAM factor graph over keyframe poses in the local ENU frame.

Factors: odometry ``BetweenFactorPose3`` between consecutive keyframes (noise
growing with the distance travelled), GPS at the antenna (robust Huber/Cauchy loss), robust ``BetweenFactorPose3`` loop closures, and
a weak prior on the first keyframe that only fixes the gauge where GPS is thin.
Odometry factors carry a mild Huber loss; a step GPS clearly contradicts (a failed
ICP, see ``odometry_breaks``) gets a loose noise so GPS bridges it.
The graph is small (a node every metre or so), so it is rebuilt and solved with
Levenberg-Marquardt (or iSAM2) in every outlier-rejection round (see
``sitemap.registration.georeference``). With ``gps.factors: per_fix`` every fix is its own
factor (``fixfactor``), with the lever arm and the time offset as variables.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from sitemap.registration import se3
from sitemap.registration.config import CalibrationConfig, GraphConfig, RegisterConfig
from sitemap.registration.fixfactor import D, FixStencil, L, fix_factor, float_attachments, stencils
from sitemap.registration.gps import GpsAttachment, GpsMeasurements, fix_residuals, to_keyframes


def X(k: int) -> int:
    return gtsam.symbol("x", k)


@dataclass
class LoopClosure:
    i: int
    j: int
    """Keyframe indices, i earlier than j."""
    T_ij: np.ndarray
    """Pose of keyframe j in keyframe i's frame, from ICP."""
    fitness: float
    rmse: float
    time_i: float = 0.0
    time_j: float = 0.0


@dataclass
class KeyframeGraph:
    odom: np.ndarray
    """K x 4 x 4 keyframe poses in the odometry frame."""
    cfg: GraphConfig
    lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """GPS antenna in the sensor frame (m)."""
    gps: list[GpsAttachment] = field(default_factory=list)
    loops: list[LoopClosure] = field(default_factory=list)
    odom_scale: tuple[float, float] = (1.0, 1.0)
    """Data-driven factor on the odometry std (translation, rotation), see ``rescale_odometry``."""
    refined: set[int] = field(default_factory=set)
    """Odometry factors k -> k+1 from GICP (``refine``): their own, tighter noise."""
    refine_sigmas: tuple[float, float, float, float] = (0.004, 0.002, 0.01, 0.02)
    """(m, m per m, deg, deg per m) of a refined step."""
    breaks: set[int] = field(default_factory=set)
    """Odometry factors k -> k+1 that GPS contradicts (failed ICP steps): loose noise."""
    loop_sigma: tuple[float, float] = (0.03, np.radians(0.1))
    """Loop-closure std: metres, radians."""
    fixes: list[FixStencil] | None = None
    """Per-fix GPS factors (``fixfactor``) instead of ``gps``'s one a keyframe; needs ``meas``, ``kf_times``."""
    meas: GpsMeasurements | None = None
    kf_times: np.ndarray | None = None
    calib: CalibrationConfig = field(default_factory=CalibrationConfig)
    lever_est: np.ndarray | None = None
    """The lever arm of the last solution (the configured one when not estimated)."""
    dt_est: float = 0.0
    """Correction to the configured GPS time offset of the last solution (s)."""
    level_sigma: float | None = None
    """Std (rad) of the first keyframe's tilt about its start where the track is too straight to fix the roll."""

    # -- factors -------------------------------------------------------------
    def _odometry_noise(self, T_rel: np.ndarray, broken: bool = False, warmup: bool = False, refined: bool = False) -> gtsam.noiseModel.Base:
        if broken:
            sr = np.radians(self.cfg.break_sigma_deg)
            return gtsam.noiseModel.Diagonal.Sigmas(np.array([sr] * 3 + [self.cfg.break_sigma_m] * 3))
        st, sr = self.odometry_sigmas(T_rel, refined)
        if warmup and not refined:  # (GICP steps do not wait for KISS-ICP's local map to fill)
            st, sr = st * self.cfg.warmup_scale, sr * self.cfg.warmup_scale
        base = gtsam.noiseModel.Diagonal.Sigmas(np.array([sr, sr, sr, st, st, st]))
        if self.cfg.odom_robust_k is None:
            return base
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(self.cfg.odom_robust_k), base)

    def odometry_sigmas(self, T_rel: np.ndarray, refined: bool = False) -> tuple[float, float]:
        """(translation m, rotation rad) std of an odometry step, after the data-driven scale."""
        d = float(np.linalg.norm(T_rel[:3, 3]))
        c = self.cfg
        a, b, ra, rb = self.refine_sigmas if refined else (c.odom_sigma_m, c.odom_sigma_per_m, c.odom_sigma_deg, c.odom_sigma_deg_per_m)
        st = (a + b * d) * self.odom_scale[0]
        sr = np.radians(ra + rb * d) * self.odom_scale[1]
        return st, float(sr)

    def rescale_odometry(self, poses: np.ndarray) -> tuple[float, float]:
        """Scale the odometry noise to what the solution shows (variance-component estimate).

        KISS-ICP's accuracy spans an order of magnitude between dense 10 Hz sweeps and
        sparse decimated ones; an odometry model that is too tight makes good GPS fixes
        look like outliers. The robust scale is the median of the squared whitened step
        errors over the chi-square median (3 dof), only on steps with GPS at both ends,
        never below the configured noise. Returns the new (translation, rotation) scale.
        """
        gps_k = {a.keyframe for a in self.gps}
        et, er = [], []
        for k in range(len(self.odom) - 1):
            if k in self.breaks or k not in gps_k or k + 1 not in gps_k:
                continue
            T_rel = se3.inv(self.odom[k]) @ self.odom[k + 1]
            err = se3.inv(T_rel) @ se3.inv(poses[k]) @ poses[k + 1]
            st, sr = self.odometry_sigmas(T_rel, k in self.refined)
            et.append(np.sum(err[:3, 3] ** 2) / st**2)
            er.append(np.sum(se3.log(err)[:3] ** 2) / sr**2)
        if len(et) < 10:
            return self.odom_scale
        chi2_median_3 = 2.366
        st_scale = self.odom_scale[0] * max(1.0, float(np.sqrt(np.median(et) / chi2_median_3)))
        sr_scale = self.odom_scale[1] * max(1.0, float(np.sqrt(np.median(er) / chi2_median_3)))
        self.odom_scale = (min(st_scale, self.cfg.max_odom_scale), min(sr_scale, self.cfg.max_odom_scale))
        return self.odom_scale

    def _gps_noise(self, sigma: np.ndarray) -> gtsam.noiseModel.Base:
        base = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigma, dtype=np.float64))
        if self.cfg.robust == "none":
            return base
        est = gtsam.noiseModel.mEstimator
        loss = est.Huber.Create(self.cfg.robust_k) if self.cfg.robust == "huber" else est.Cauchy.Create(self.cfg.robust_k)
        return gtsam.noiseModel.Robust.Create(loss, base)

    def build(self, initial: np.ndarray) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        g = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        K = len(self.odom)
        for k in range(K):
            values.insert(X(k), gtsam.Pose3(initial[k]))
        # Gauge only: 10 m / 10 deg, so it never competes with GPS (on a straight track the
        # tilt about the body's x and y axes: ``level_sigma``).
        tilt = 0.17 if self.level_sigma is None else self.level_sigma
        g.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(initial[0]), gtsam.noiseModel.Diagonal.Sigmas(np.array([tilt, tilt, 0.17] + [10.0] * 3))))
        path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.odom[:, :3, 3], axis=0), axis=1))])
        for k in range(K - 1):
            T_rel = se3.inv(self.odom[k]) @ self.odom[k + 1]
            noise = self._odometry_noise(T_rel, k in self.breaks, path[k] < self.cfg.warmup_m, k in self.refined)
            g.add(gtsam.BetweenFactorPose3(X(k), X(k + 1), gtsam.Pose3(T_rel), noise))
        arm = np.asarray(self.lever_arm, dtype=np.float64)
        if self.fixes is not None:
            self._add_fixes(g, values, arm)
        else:
            for a in self.gps:
                g.add(gtsam.GPSFactorArm(X(a.keyframe), a.enu, arm, self._gps_noise(a.sigma)))
        if self.loops:
            sm, sr = self.loop_sigma
            base = gtsam.noiseModel.Diagonal.Sigmas(np.array([sr] * 3 + [sm] * 3))
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(1.0), base)
            for lc in self.loops:
                g.add(gtsam.BetweenFactorPose3(X(lc.i), X(lc.j), gtsam.Pose3(lc.T_ij), noise))
        return g, values

    @property
    def estimates_lever(self) -> bool:
        return self.fixes is not None and self.calib.estimate_lever_arm

    @property
    def estimates_offset(self) -> bool:
        return self.fixes is not None and self.calib.estimate_time_offset

    def _add_fixes(self, g: gtsam.NonlinearFactorGraph, values: gtsam.Values, arm: np.ndarray) -> None:
        meas, kt, c = self.meas, self.kf_times, self.calib
        el, eo = self.estimates_lever, self.estimates_offset
        if el:
            values.insert(L(), self.lever_est if self.lever_est is not None else arm)
            g.add(gtsam.PriorFactorVector(L(), arm, gtsam.noiseModel.Isotropic.Sigma(3, c.lever_arm_sigma_m)))
        if eo:
            values.insert(D(), np.array([self.dt_est]))
            g.add(gtsam.PriorFactorVector(D(), np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, c.time_offset_sigma_s)))
        for st in self.fixes:
            i = st.fix
            keys = [X(int(k)) for k in st.nodes]
            g.add(fix_factor(keys, kt[st.nodes], float(meas.time[i]), meas.enu[i], self._gps_noise(meas.sigma[i]), arm, el, eo))
        for a in float_attachments(meas, self.gps):
            k = a.keyframe
            g.add(fix_factor([X(k)], kt[k : k + 1], float(kt[k]), a.enu, self._gps_noise(a.sigma), arm, el, eo))

    def lever_arm_now(self) -> np.ndarray:
        return np.asarray(self.lever_arm if self.lever_est is None else self.lever_est, dtype=np.float64)

    def shifted(self, meas: GpsMeasurements) -> GpsMeasurements:
        """``meas`` on the LiDAR clock with the estimated time-offset correction."""
        if self.dt_est == 0.0:
            return meas
        return GpsMeasurements(meas.rows, meas.time + self.dt_est, meas.enu, meas.sigma, meas.fix)

    # -- solving -------------------------------------------------------------
    def optimize(self, initial: np.ndarray) -> np.ndarray:
        g, values = self.build(initial)
        if self.cfg.optimizer == "isam2":
            params = gtsam.ISAM2Params()
            params.setRelinearizeThreshold(1e-3)
            params.relinearizeSkip = 1
            isam = gtsam.ISAM2(params)
            isam.update(g, values)
            for _ in range(self.cfg.max_iterations // 10):  # extra relinearisation steps to convergence
                isam.update()
            result = isam.calculateEstimate()
        else:
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(self.cfg.max_iterations)
            params.setRelativeErrorTol(1e-7)
            params.setAbsoluteErrorTol(1e-7)
            result = gtsam.LevenbergMarquardtOptimizer(g, values, params).optimize()
        if self.estimates_lever:
            self.lever_est = np.asarray(result.atVector(L()), dtype=np.float64)
        if self.estimates_offset:
            self.dt_est = float(result.atVector(D())[0])
        return np.stack([result.atPose3(X(k)).matrix() for k in range(len(self.odom))])


def odometry_breaks(odom: np.ndarray, gps: list[GpsAttachment], A: np.ndarray, lever_arm: np.ndarray, cfg: GraphConfig) -> list[tuple[int, float]]:
    """Odometry steps between consecutive keyframes that GPS contradicts: (k, mismatch m).

    With the rough alignment ``A``, the offset between the odometry's antenna and GPS
    changes slowly (drift, centimetres a step). A failed ICP step makes it jump once,
    by more than ``break_threshold_m`` + 3 sigma; a GPS outlier makes it jump out and
    back (two jumps that cancel within a few keyframes), which is not a break. Only
    steps with GPS at both ends are tested: an outage is bridged by odometry, not
    judged by it.
    """
    by_k = {a.keyframe: a for a in gps}
    arm = np.asarray(lever_arm, dtype=np.float64)
    ant = se3.apply(A, np.einsum("nij,j->ni", odom[:, :3, :3], arm) + odom[:, :3, 3])
    jumps: dict[int, tuple[np.ndarray, float]] = {}
    for k in range(len(odom) - 1):
        a, b = by_k.get(k), by_k.get(k + 1)
        if a is None or b is None:
            continue
        j = (ant[k + 1] - b.enu) - (ant[k] - a.enu)
        tol = cfg.break_threshold_m + 3.0 * float(np.linalg.norm(np.hypot(a.sigma, b.sigma)))
        if np.linalg.norm(j) > tol:
            jumps[k] = (j, tol)
    spikes: set[int] = set()
    for k, (j, tol) in jumps.items():
        # Out and back within a few keyframes; the steps between count too, so outliers on
        # neighbouring keyframes (out, across, back: no two of the jumps cancel) are spikes.
        total = j.copy()
        for m in range(k + 1, k + 4):
            if m - 1 != k and (m - 1) in by_k and m in by_k and (m - 1) not in jumps:
                total += (ant[m] - by_k[m].enu) - (ant[m - 1] - by_k[m - 1].enu)
            if m in jumps:
                total += jumps[m][0]
                if np.linalg.norm(total) <= max(tol, jumps[m][1]):
                    spikes |= set(range(k, m + 1)) & set(jumps)
                    break
    return [(k, float(np.linalg.norm(j))) for k, (j, _) in sorted(jumps.items()) if k not in spikes]


def solve(
    graph: KeyframeGraph,
    X0: np.ndarray,
    meas: GpsMeasurements,
    times: np.ndarray,
    odom: np.ndarray,
    keyframes: np.ndarray,
    cfg: RegisterConfig,
    active: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Solve; classify fixes against the solution; re-solve without the outliers until the set settles.

    ``times``/``odom``: every sweep's time and odometry pose; ``keyframes``: the
    graph's nodes among them. Every round re-tests all fixes, so a good fix that
    looked bad only because a gross outlier bent the first solution comes back.
    Returns (keyframe poses, sweep poses, active fixes, rounds).
    """
    active = np.ones(len(meas), bool) if active is None else active
    kf_times = times[keyframes]
    j = np.clip(np.searchsorted(times, meas.time), 1, len(times) - 1)
    gap = times[j] - times[j - 1]
    sigma = np.hypot(meas.sigma, (cfg.graph.interpolation_sigma_per_s * gap)[:, None])
    X = graph.optimize(X0)
    for _ in range(cfg.graph.odom_noise_rounds):
        before = graph.odom_scale
        if np.allclose(graph.rescale_odometry(X), before, rtol=0.1):
            break
        X = graph.optimize(X)
    poses = correct_sweeps(times, odom, keyframes, X, graph.breaks | graph.refined)
    rounds = 1
    while cfg.graph.reject_outliers and rounds < cfg.graph.max_rounds:
        w = np.linalg.norm(fix_residuals(graph.shifted(meas), times, poses, graph.lever_arm_now()) / sigma, axis=1)
        keep = ~(w > cfg.graph.outlier_threshold)  # NaN (outside the sweeps) stays in: unused anyway
        if np.array_equal(keep, active):
            break
        active = keep
        graph.gps = to_keyframes(meas, active, kf_times, cfg.gps.max_gap_s)
        if graph.fixes is not None:
            graph.fixes = stencils(meas, active, kf_times)
        X = graph.optimize(X)
        poses = correct_sweeps(times, odom, keyframes, X, graph.breaks | graph.refined)
        rounds += 1
    return X, poses, active, rounds


def correct_sweeps(times: np.ndarray, odom: np.ndarray, keyframes: np.ndarray, X: np.ndarray, breaks: set[int] | frozenset[int] = frozenset()) -> np.ndarray:
    """Poses of all sweeps from the optimised keyframes ``X``.

    Between keyframes a and b the sweep follows the odometry from a, and the
    mismatch E between that odometry and the optimised b is spread along the
    segment (a fraction of E by time), so the poses meet X at both ends. Across an
    odometry break the odometry is worthless, and across a GICP-refined 10 Hz step
    (``refine``) KISS-ICP's steps inside it are worse than the vehicle's smooth motion
    (centimetres against millimetres over 0.3 s, bench/register.md): poses in those
    ``breaks`` are interpolated from a to b.
    """
    out = np.empty_like(odom)
    out[keyframes[0]] = X[0]
    for k in range(len(keyframes) - 1):
        a, b = int(keyframes[k]), int(keyframes[k + 1])
        inv_a = se3.inv(odom[a])
        E = se3.inv(X[k] @ inv_a @ odom[b]) @ X[k + 1]
        span = times[b] - times[a]
        if k in breaks:
            for i in range(a + 1, b + 1):
                out[i] = se3.interpolate(X[k], X[k + 1], (times[i] - times[a]) / span if span > 0 else 1.0)
            continue
        for i in range(a + 1, b + 1):
            f = (times[i] - times[a]) / span if span > 0 else 1.0
            out[i] = X[k] @ inv_a @ odom[i] @ se3.scale(E, f)
    out[: keyframes[0]] = X[0]  # (keyframe 0 is sweep 0: nothing before it)
    return out
