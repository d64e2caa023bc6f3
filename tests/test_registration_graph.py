"""The GTSAM keyframe graph on generated pose chains (no LiDAR): GPS at the antenna,
outlier rejection, outages bridged by odometry, odometry breaks, noise floors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sitemap.registration import se3
from sitemap.registration.config import GpsConfig, RegisterConfig
from sitemap.registration.gps import GpsMeasurements, align, fix_sigmas, interpolate, outages, to_keyframes
from sitemap.registration.graph import KeyframeGraph, correct_sweeps, odometry_breaks, solve
from sitemap.types import Trajectory

LEVER = np.array([-0.4, 0.25, 0.6])


def true_poses(t: np.ndarray) -> np.ndarray:
    """A smooth 3-D loop (ellipse 20 x 12 m, gentle hills), heading along the tangent, some roll/pitch."""
    s = 2 * np.pi * t / t[-1] * 0.95
    x, y, z = 20 * np.cos(s), 12 * np.sin(s), 0.6 * np.sin(2 * s)
    yaw = np.arctan2(12 * np.cos(s), -20 * np.sin(s))
    T = np.tile(np.eye(4), (t.size, 1, 1))
    T[:, :3, :3] = Rotation.from_euler("zyx", np.column_stack([yaw, 0.03 * np.sin(3 * s), 0.02 * np.cos(2 * s)])).as_matrix()
    T[:, :3, 3] = np.column_stack([x, y, z])
    return T


def odometry(T: np.ndarray, rng: np.random.Generator, sigma_m: float = 0.005, sigma_rad: float = 0.0005) -> np.ndarray:
    """The chain of true relative motions with noise, in the first pose's frame (as KISS-ICP reports)."""
    out = [np.eye(4)]
    for k in range(1, len(T)):
        rel = se3.inv(T[k - 1]) @ T[k]
        noise = se3.exp(np.concatenate([rng.normal(0, sigma_rad, 3), rng.normal(0, sigma_m, 3)]))
        out.append(out[-1] @ rel @ noise)
    return np.stack(out)


def gps(t_fix: np.ndarray, T_truth: Trajectory, rng: np.random.Generator, std=(0.02, 0.02, 0.04)) -> tuple[GpsMeasurements, np.ndarray]:
    P = T_truth.interpolate(t_fix)
    ant = np.einsum("nij,j->ni", P[:, :3, :3], LEVER) + P[:, :3, 3]
    sd = np.tile(np.asarray(std, dtype=float), (t_fix.size, 1))
    meas = GpsMeasurements(np.arange(t_fix.size), t_fix, ant + rng.normal(size=ant.shape) * sd, sd, np.full(t_fix.size, 4))
    return meas, ant


def run_graph(times, odo, meas, cfg: RegisterConfig, keyframes=None):
    kf = np.arange(len(times)) if keyframes is None else keyframes
    atts = to_keyframes(meas, np.ones(len(meas), bool), times[kf], cfg.gps.max_gap_s)
    ant = np.stack([se3.apply(odo[kf][a.keyframe], LEVER[None])[0] for a in atts])
    A = align(ant, np.stack([a.enu for a in atts]), np.stack([a.sigma for a in atts]))
    g = KeyframeGraph(odo[kf], cfg.graph, LEVER, atts)
    g.breaks = {k for k, _ in odometry_breaks(odo[kf], atts, A, LEVER, cfg.graph)}
    X, poses, active, rounds = solve(g, A @ odo[kf], meas, times, odo, kf, cfg)
    return g, X, poses, active


def ate(poses: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((poses[:, :3, 3] - truth[:, :3, 3]) ** 2, axis=1))))


@pytest.fixture(scope="module")
def chain():
    rng = np.random.default_rng(7)
    times = np.arange(0.0, 120.0, 1.0)  # a sweep (keyframe) a second, ~1 m apart
    T = true_poses(times)
    return times, T, odometry(T, rng), Trajectory(times, T, "ENU")


def test_clean_gps_recovers_absolute_poses_with_lever_arm(chain):
    times, T, odo, truth = chain
    rng = np.random.default_rng(1)
    meas, _ = gps(np.arange(0.0, 119.01, 0.2), truth, rng)
    g, X, poses, active = run_graph(times, odo, meas, RegisterConfig())
    assert ate(poses, T) < 0.03  # GPS 2/2/4 cm, one interpolated position a keyframe
    rot = np.array([se3.angle_deg(se3.inv(a) @ b) for a, b in zip(T, poses)])
    assert np.sqrt(np.mean(rot**2)) < 0.25 and rot.max() < 0.5  # odometry alone drifts 0.3 deg
    assert active.all(), "no clean fix may be rejected"
    assert not g.breaks


def test_wrong_lever_arm_is_worse(chain):
    # The antenna is 0.77 m from the sensor: ignoring it must show (guards the factor's arm).
    times, T, odo, truth = chain
    meas, _ = gps(np.arange(0.0, 119.01, 0.2), truth, np.random.default_rng(1))
    atts = to_keyframes(meas, np.ones(len(meas), bool), times, 1.0)
    g = KeyframeGraph(odo, RegisterConfig().graph, np.zeros(3), atts)
    ant = odo[:, :3, 3][[a.keyframe for a in atts]]
    A = align(ant, np.stack([a.enu for a in atts]), np.stack([a.sigma for a in atts]))
    X = g.optimize(A @ odo)
    assert ate(X, T) > 0.3


def test_outliers_rejected_and_outage_bridged(chain):
    times, T, odo, truth = chain
    rng = np.random.default_rng(2)
    t_fix = np.arange(0.0, 119.01, 0.2)
    t_fix = t_fix[(t_fix < 40.0) | (t_fix > 55.0)]  # a 15 s outage
    meas, _ = gps(t_fix, truth, rng)
    bad = np.array([30, 170, 260, 400, 500])
    d = rng.normal(size=(5, 3))
    d[:, 2] *= 0.5
    meas.enu[bad] += d / np.linalg.norm(d, axis=1)[:, None] * rng.uniform(2.0, 8.0, 5)[:, None]
    g, X, poses, active = run_graph(times, odo, meas, RegisterConfig())
    assert set(np.flatnonzero(~active)) == set(bad)
    assert ate(poses, T) < 0.03
    inside = (times > 40.0) & (times < 55.0)
    assert np.abs(poses[inside, :3, 3] - T[inside, :3, 3]).max() < 0.1, "odometry bridges the outage"
    assert outages(meas.time[active], times[0], times[-1], 1.0) == [(pytest.approx(39.8), pytest.approx(55.2))]


def test_robust_loss_is_what_keeps_outliers_out(chain):
    # Without the robust loss and without rejection the outliers bend the trajectory.
    times, T, odo, truth = chain
    rng = np.random.default_rng(3)
    meas, _ = gps(np.arange(0.0, 119.01, 0.2), truth, rng)
    bad = np.array([50, 200, 350, 500])
    meas.enu[bad] += np.array([6.0, -5.0, 1.0])
    plain = RegisterConfig.model_validate({"graph": {"robust": "none", "reject_outliers": False}})
    huber = RegisterConfig.model_validate({"graph": {"reject_outliers": False}})
    _, _, p_plain, _ = run_graph(times, odo, meas, plain)
    _, _, p_huber, _ = run_graph(times, odo, meas, huber)
    assert ate(p_huber, T) < 0.03
    assert ate(p_plain, T) > 2 * ate(p_huber, T)


def test_odometry_break_is_bridged_by_gps(chain):
    times, T, _, truth = chain
    rng = np.random.default_rng(4)
    odo = odometry(T, rng)
    jump = np.eye(4)
    jump[:3, 3] = [1.2, -0.4, 0.0]  # one failed ICP step
    odo[60:] = odo[59] @ jump @ se3.inv(odo[59]) @ odo[60:]
    meas, _ = gps(np.arange(0.0, 119.01, 0.2), truth, rng)
    g, X, poses, active = run_graph(times, odo, meas, RegisterConfig())
    assert g.breaks == {59}
    assert ate(poses, T) < 0.03
    assert active.all()


def test_keyframes_sparser_than_sweeps(chain):
    # Sweeps between keyframes follow the corrected odometry and meet the keyframes.
    times, T, odo, truth = chain
    meas, _ = gps(np.arange(0.0, 119.01, 0.2), truth, np.random.default_rng(5))
    kf = np.arange(0, len(times), 4)
    if kf[-1] != len(times) - 1:
        kf = np.append(kf, len(times) - 1)
    g, X, poses, active = run_graph(times, odo, meas, RegisterConfig(), keyframes=kf)
    assert np.allclose(poses[kf], X)
    assert ate(poses, T) < 0.04  # (the first 6 m have loose odometry: KISS-ICP warm-up)


def test_correct_sweeps_meets_keyframes_exactly():
    rng = np.random.default_rng(0)
    times = np.arange(10.0)
    odo = odometry(true_poses(times), rng, 0.05, 0.01)
    kf = np.array([0, 3, 7, 9])
    X = np.stack([se3.exp(rng.normal(0, 0.1, 6)) @ odo[k] for k in kf])
    X[2][:3, :3] = X[1][:3, :3]  # a pure translation across the broken segment 3 -> 7
    out = correct_sweeps(times, odo, kf, X, breaks={1})
    assert np.allclose(out[kf], X, atol=1e-9)
    # inside a broken segment the odometry is ignored: poses move linearly from keyframe to keyframe
    for i in (4, 5, 6):
        f = (times[i] - times[3]) / (times[7] - times[3])
        assert np.allclose(out[i][:3, 3], X[1][:3, 3] + f * (X[2][:3, 3] - X[1][:3, 3]), atol=1e-6)
        assert np.allclose(out[i][:3, :3], X[1][:3, :3], atol=1e-9)


def test_zero_or_missing_std_is_floored_by_quality():
    cfg = GpsConfig()
    std = np.array([[0.0, 0.0, 0.0], [np.nan, np.nan, np.nan], [0.0, 0.01, 0.0], [0.001, 0.001, 0.001]])
    fix = np.array([4, 4, 2, 1])
    s = fix_sigmas(std, fix, cfg)
    assert np.all(s > 0)
    assert np.allclose(s[1], cfg.default_std_fixed)
    assert np.all(s[0] >= cfg.floor_fixed_m) and np.all(s[2] >= cfg.floor_float_m) and np.all(s[3] >= cfg.floor_single_m)
    assert s[3].min() > s[2].max() > s[0].max(), "single >> float >> fixed"


def test_zero_std_fixes_do_not_make_the_graph_singular(chain):
    times, T, odo, truth = chain
    meas, _ = gps(np.arange(0.0, 119.01, 0.2), truth, np.random.default_rng(6), std=(0.0, 0.0, 0.0))
    meas.sigma[:] = fix_sigmas(np.zeros((len(meas), 3)), meas.fix, GpsConfig())
    g, X, poses, active = run_graph(times, odo, meas, RegisterConfig())
    assert np.all(np.isfinite(poses)) and ate(poses, T) < 0.05


def test_interpolation_to_keyframe_times_respects_gaps():
    t = np.array([0.0, 0.2, 0.4, 3.0, 3.2])
    enu = np.column_stack([t, 2 * t, np.zeros_like(t)])
    m = GpsMeasurements(np.arange(5), t, enu, np.full((5, 3), 0.02), np.full(5, 4))
    e, s, ok, pairs = interpolate(m, np.ones(5, bool), np.array([-0.1, 0.1, 0.4, 1.5, 3.1, 3.3]), 1.0)
    assert ok.tolist() == [False, True, True, False, True, False]
    assert np.allclose(e[1], [0.1, 0.2, 0.0]) and np.allclose(e[4], [3.1, 6.2, 0.0])
    assert pairs[1].tolist() == [0, 1]
    # a rejected fix is skipped: 0.3 then lies between fixes 0 and 2
    active = np.array([True, False, True, True, True])
    e, s, ok, pairs = interpolate(m, active, np.array([0.3]), 1.0)
    assert ok[0] and pairs[0].tolist() == [0, 2] and np.allclose(e[0], [0.3, 0.6, 0.0])


def test_isam2_agrees_with_levenberg_marquardt(chain):
    times, T, odo, truth = chain
    meas, _ = gps(np.arange(0.0, 119.01, 0.2), truth, np.random.default_rng(8))
    _, _, p_lm, _ = run_graph(times, odo, meas, RegisterConfig())
    _, _, p_isam, _ = run_graph(times, odo, meas, RegisterConfig.model_validate({"graph": {"optimizer": "isam2"}}))
    assert ate(p_isam, T) < 0.03
    assert np.abs(p_isam[:, :3, 3] - p_lm[:, :3, 3]).max() < 0.01


def test_outliers_on_neighbouring_keyframes_are_not_odometry_breaks(chain):
    # Two multipath outliers on consecutive keyframes: the offset jumps out, across and back,
    # and no two of the jumps cancel. They are GPS spikes; calling them odometry breaks would cut
    # the attitude of one part of the track off from the rest (roll about a straight stretch
    # is seen only through the turns).
    times, T, odo, truth = chain
    rng = np.random.default_rng(6)
    t_fix = np.round(np.arange(0.0, 119.01, 0.2), 6)
    meas, _ = gps(t_fix, truth, rng)
    _, _, clean, _ = run_graph(times, odo, meas, RegisterConfig())
    bad = np.flatnonzero(np.isin(t_fix, [60.0, 61.0]))
    meas.enu[bad] += np.array([[3.0, 1.0, 0.5], [-1.0, -4.0, 0.2]])
    g, X, poses, active = run_graph(times, odo, meas, RegisterConfig())
    assert g.breaks == set()
    assert set(np.flatnonzero(~active)) == set(bad)
    assert ate(poses, T) < 0.03
    rot = np.array([se3.angle_deg(se3.inv(a) @ b) for a, b in zip(T, poses)])
    rot_clean = np.array([se3.angle_deg(se3.inv(a) @ b) for a, b in zip(T, clean)])
    assert rot.max() < rot_clean.max() + 0.05  # attitude as good as without the outliers
