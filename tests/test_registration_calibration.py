"""Per-fix GPS factors with the lever arm and the GPS time offset as graph variables
(``sitemap.registration.fixfactor``), on generated pose chains with known truth (no LiDAR)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from test_registration_graph import LEVER, ate, odometry, true_poses

from sitemap.registration import se3
from sitemap.registration.config import RegisterConfig
from sitemap.registration.fixfactor import D, L, fix_factor, lagrange, stencils
from sitemap.registration.gps import GpsMeasurements, align, to_keyframes
from sitemap.registration.graph import KeyframeGraph, solve


def test_lagrange_weights_reproduce_cubics():
    nodes = np.array([0.0, 1.1, 2.5, 3.6])
    for t in (0.3, 1.7, 3.0):
        w, dw = lagrange(t, nodes)
        for c in ([1, 0, 0, 0], [0.2, -1.0, 0.5, 0.3]):
            f = np.polynomial.Polynomial(c)
            assert w @ f(nodes) == pytest.approx(f(t), abs=1e-12)
            assert dw @ f(nodes) == pytest.approx(f.deriv()(t), abs=1e-12)


def test_fix_factor_jacobians_match_finite_differences():
    rng = np.random.default_rng(0)
    keys = [gtsam.symbol("x", k) for k in range(4)]
    v = gtsam.Values()
    for k in keys:
        v.insert(k, gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.3), rng.normal(size=3)))
    v.insert(L(), LEVER)
    v.insert(D(), np.array([0.01]))
    f = fix_factor(keys, np.array([0.0, 1.2, 2.4, 3.6]), 1.7, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1.0), LEVER, True, True)
    A, _ = f.linearize(v).jacobian()
    e0 = f.unwhitenedError(v)
    cols = []
    for k in [*keys, L(), D()]:
        dim = 6 if k in keys else (3 if k == L() else 1)
        for j in range(dim):
            d = np.zeros(dim)
            d[j] = 1e-6
            v2 = gtsam.Values(v)
            v2.update(k, v.atPose3(k).retract(d) if k in keys else v.atVector(k) + d)
            cols.append((f.unwhitenedError(v2) - e0) / 1e-6)
    assert np.abs(A - np.column_stack(cols)).max() < 1e-5


def _chain(lever_true: np.ndarray, offset_true: float, seed: int = 3):
    """Keyframes 1.2 s apart on a loop with turns; 5 Hz fixed-RTK fixes (2/2/4 cm, independent)
    of the antenna at ``lever_true``, stamped on a GPS clock ``offset_true`` behind the LiDAR's."""
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, 60.0, 1.2)
    T = true_poses(times)
    t_lidar = np.arange(0.2, 58.6, 0.2)
    P = true_poses(np.append(t_lidar, times[-1]))[:-1]  # the same path (true_poses scales by the last time)
    ant = np.einsum("nij,j->ni", P[:, :3, :3], lever_true) + P[:, :3, 3]
    sd = np.tile([0.02, 0.02, 0.04], (t_lidar.size, 1))
    meas = GpsMeasurements(np.arange(t_lidar.size), t_lidar - offset_true, ant + rng.normal(size=ant.shape) * sd, sd, np.full(t_lidar.size, 4))
    return times, T, odometry(T, rng), meas


def _solve(times, odo, meas, cfg):
    atts = to_keyframes(meas, np.ones(len(meas), bool), times, cfg.gps.max_gap_s)
    ant = np.stack([se3.apply(odo[a.keyframe], LEVER[None])[0] for a in atts])
    A = align(ant, np.stack([a.enu for a in atts]), np.stack([a.sigma for a in atts]))
    g = KeyframeGraph(odo, cfg.graph, LEVER, atts, calib=cfg.calibration)
    if cfg.gps.factors == "per_fix":
        g.meas, g.kf_times = meas, times
        g.fixes = stencils(meas, np.ones(len(meas), bool), times)
    kf = np.arange(len(times))
    X, poses, active, _ = solve(g, A @ odo, meas, times, odo, kf, cfg)
    return g, poses


def test_every_fix_counts_between_sparse_keyframes():
    """Six fixes between keyframes 1.2 s apart: one factor each beats one interpolated value a keyframe."""
    times, T, odo, meas = _chain(LEVER, 0.0)
    _, per_fix = _solve(times, odo, meas, RegisterConfig())
    _, per_kf = _solve(times, odo, meas, RegisterConfig.model_validate({"gps": {"factors": "per_keyframe"}}))
    assert ate(per_fix, T) < 0.8 * ate(per_kf, T)
    assert ate(per_fix, T) < 0.02


def test_estimation_moves_a_wrong_time_offset_and_lever_arm_toward_the_truth():
    lever_true, offset_true = LEVER + np.array([0.0, -0.05, 0.0]), -0.03
    times, T, odo, meas = _chain(lever_true, offset_true)
    est = RegisterConfig.model_validate({"calibration": {"estimate_lever_arm": True, "estimate_time_offset": True}})
    g, poses = _solve(times, odo, meas, est)
    assert abs(g.dt_est - offset_true) < 0.7 * abs(offset_true)
    assert abs(g.lever_est[1] - lever_true[1]) < 0.7 * 0.05  # sideways: the turns show it
    _, fixed = _solve(times, odo, meas, RegisterConfig())
    assert ate(poses, T) < ate(fixed, T)
