"""KISS-ICP odometry on real Ouster returns, deskewing against simulator truth, loop-closure ICP."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitemap.io.survey import SurveyConfig
from sitemap.registration import se3
from sitemap.registration.config import LoopConfig, OdometryConfig
from sitemap.registration.loops import Submap, align, candidates
from sitemap.registration.odometry import Odometry, deskew, kiss_config
from sitemap.types import Sweep

OUSTER = Path(__file__).parent / "data" / "ouster" / "derived_xyz_frames.npz"


def _ouster():
    """The three real frames, their start times, the recorded poses (4 x 4) and a fresh KISS-ICP odometry."""
    d = np.load(OUSTER)
    rec = np.tile(np.eye(4), (3, 1, 1))
    rec[:, :3, :] = d["poses_kitti"]
    sc = SurveyConfig()
    return d, d["frame_start_timestamp_ns"] * 1e-9, rec, Odometry(OdometryConfig(), sc.min_range_m, sc.max_range_m)


def test_ouster_os1_128_relative_poses():
    """Three consecutive real OS-1-128 frames (no GPS): KISS-ICP recovers the recorded motion."""
    d, t, rec, odo = _ouster()
    poses = [odo.register(Sweep(time=float(t[i]), points=d[f"xyz_{i}"].astype(np.float64))).pose for i in range(3)]
    for i in (1, 2):
        want = se3.inv(rec[i - 1]) @ rec[i]
        got = se3.inv(poses[i - 1]) @ poses[i]
        err = se3.inv(want) @ got
        assert np.linalg.norm(err[:3, 3]) < 0.05, f"frame {i}: {np.linalg.norm(err[:3, 3]):.3f} m"
        assert se3.angle_deg(err) < 0.5
    assert np.linalg.norm(want[:3, 3]) > 0.2  # the sensor really moved (~0.25 m a frame)


def test_gicp_step_on_real_ouster_frames():
    """The GICP step (``refine``) from KISS-ICP's on the same real frames: within the same tolerance."""
    from sitemap.registration.config import RefineConfig
    from sitemap.registration.refine import StepRefiner

    d, t, rec, odo = _ouster()
    # 10 Hz frames, refined here only to test it; 0.5 m voxels: these frames are 5x denser than the simulator's
    ref = StepRefiner(RefineConfig(min_interval_s=0.0, voxel_m=0.5, max_correspondence_m=1.5))
    for i in range(3):
        step = odo.register(Sweep(time=float(t[i]), points=d[f"xyz_{i}"].astype(np.float64)))
        got = ref.add(step.pose, step.points, step.time)
        if i == 0:
            assert got is None
            continue
        assert got is not None
        err = se3.inv(se3.inv(rec[i - 1]) @ rec[i]) @ got
        assert np.linalg.norm(err[:3, 3]) < 0.05, f"frame {i}: {np.linalg.norm(err[:3, 3]):.3f} m"
        assert se3.angle_deg(err) < 0.5


@pytest.fixture(scope="module")
def two_sweeps(tmp_path_factory):
    from sitemap.io import open_survey
    from sitemap.synth import SynthConfig, make_survey

    d = tmp_path_factory.mktemp("deskew")
    truth = make_survey(d, SynthConfig(duration_s=0.5, sweep_period_s=0.5, columns=512, speed_m_s=2.0, design_kml=False))
    return list(open_survey(d).sweeps()), truth


def test_deskew_matches_per_point_truth(two_sweeps):
    """Raw points (each in the sensor frame at its firing time) deskewed with the true motion
    land where the truth puts them, to a few millimetres; without deskewing they are off by the
    distance driven during the sweep. The motion may be given over a longer interval than the
    sweep (decimated surveys): it is scaled to the sweep's own time span."""
    from kiss_icp.preprocess import get_preprocessor

    sweeps, truth = two_sweeps
    sw = sweeps[0]
    pre = get_preprocessor(kiss_config(OdometryConfig(), 0.0, 1000.0))
    want = truth.points_enu(sw.points, sw.time, sw.times)
    T0 = truth.pose_enu_at(np.array([sw.time]))[0]
    raw = se3.apply(T0, deskew(pre, sw, None, None))
    assert np.percentile(np.linalg.norm(raw - want, axis=1), 95) > 0.1  # 2 m/s x 0.1 s sweep
    for dt, tol in ((0.1, 0.005), (0.2, 0.03)):
        # (the vehicle pitches over the terrain, so a 0.2 s motion is not exactly the 0.1 s one)
        T1 = truth.pose_enu_at(np.array([sw.time + dt]))[0]
        got = se3.apply(T0, deskew(pre, sw, se3.inv(T0) @ T1, dt))
        err = np.linalg.norm(got - want, axis=1)
        assert np.percentile(err, 95) < tol, (dt, np.percentile(err, 95))


def test_odometry_seeds_from_gps_distance_on_a_long_first_step(tmp_path):
    """Sweeps 2 m and 2 s apart, no motion prior yet: plain ICP stalls short of the step;
    restarting it at the GPS distance finds it."""
    from sitemap.io import open_survey
    from sitemap.synth import SynthConfig, make_survey

    truth = make_survey(tmp_path, SynthConfig(duration_s=2.0, sweep_period_s=2.0, columns=512, speed_m_s=1.0, design_kml=False))
    sweeps = list(open_survey(tmp_path).sweeps())
    true_rel = se3.inv(truth.poses_enu[0]) @ truth.poses_enu[1]
    errors = []
    for gps_step in (None, (float(np.linalg.norm(true_rel[:3, 3])), 0.3)):
        odo = Odometry(OdometryConfig(), 0.5, 60.0)
        odo.register(sweeps[0])
        step = odo.register(sweeps[1], gps_step=gps_step)
        errors.append(float(np.linalg.norm((se3.inv(true_rel) @ step.pose)[:3, 3])))
    assert errors[0] > 0.5, "this step defeats plain ICP (else the test shows nothing)"
    assert errors[1] < 0.1 and step.reseeded


def _room(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random samples of a structured scene: ground, three walls, two boxes (m)."""
    parts = [
        np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-15, 15, n), rng.normal(0, 0.01, n)]),
        np.column_stack([rng.uniform(-15, 15, n // 3), np.full(n // 3, 12.0), rng.uniform(0, 4, n // 3)]),
        np.column_stack([np.full(n // 3, -14.0), rng.uniform(-15, 15, n // 3), rng.uniform(0, 4, n // 3)]),
        np.column_stack([rng.uniform(-5, 10, n // 4), np.full(n // 4, -9.0) + 0.2 * rng.uniform(-5, 10, n // 4), rng.uniform(0, 3, n // 4)]),
        np.column_stack([rng.uniform(2, 4, n // 6), rng.uniform(2, 5, n // 6), np.full(n // 6, 2.0)]),
        np.column_stack([np.full(n // 6, -3.0), rng.uniform(-2, 1, n // 6), rng.uniform(0, 2.5, n // 6)]),
    ]
    pts = np.vstack(parts)
    return pts + rng.normal(0, 0.01, pts.shape)  # 1 cm range noise


def test_loop_icp_recovers_relative_pose_and_rejects_far_guesses():
    rng = np.random.default_rng(0)
    cfg = LoopConfig()
    T_ij = se3.exp(np.array([0.0, 0.0, np.radians(20.0), 1.5, -0.8, 0.05]))
    world = _room(rng, 20000)
    target = Submap(0, 0.0, 0.0, world.astype(np.float32))
    source = Submap(5, 60.0, 80.0, se3.apply(se3.inv(T_ij), _room(rng, 20000)).astype(np.float32))
    guess = T_ij @ se3.exp(np.array([0.01, -0.01, np.radians(2.0), 0.3, 0.2, -0.05]))
    T, att = align(target, source, guess, cfg)
    err = se3.inv(T_ij) @ T
    assert att.accepted
    assert np.linalg.norm(err[:3, 3]) < 0.03 and se3.angle_deg(err) < 0.2
    # a different place (the scene mirrored) must not be accepted
    other = Submap(9, 90.0, 120.0, (_room(rng, 20000) * np.array([-1.0, 1.0, 1.0]) + np.array([3.0, 0, 0])).astype(np.float32))
    _, att2 = align(target, other, guess, cfg)
    assert not att2.accepted


def test_loop_candidates_are_revisits_only():
    cfg = LoopConfig()
    # a 100 m loop driven once and a bit: submaps every 3 m, back at the start after 100 m
    s = np.arange(0, 110, 3.0)
    ang = 2 * np.pi * s / 100.0
    poses = np.tile(np.eye(4), (s.size, 1, 1))
    poses[:, 0, 3], poses[:, 1, 3] = 16 * np.cos(ang), 16 * np.sin(ang)
    subs = [Submap(k, float(si), float(si), np.zeros((1, 3), np.float32)) for k, si in enumerate(s)]
    pairs = candidates(subs, poses, cfg)
    assert pairs, "the return to the start is a candidate"
    for i, j in pairs:
        assert s[j] - s[i] >= cfg.min_path_m
        assert np.linalg.norm(poses[i, :3, 3] - poses[j, :3, 3]) <= cfg.search_radius_m
        assert s[j] > 90  # only on the second pass over the start


def test_gicp_keyframe_steps_on_10hz_sweeps_match_the_truth(tmp_path):
    """Consecutive 10 Hz sweeps: KISS-ICP registers one sweep every 0.3 s (the others are
    interpolated) and each keyframe step is refined by GICP with the deskew iterated; the
    refined steps match the simulator's true motion between the keyframes' reference times
    to millimetres, several times closer than KISS-ICP's own."""
    from sitemap.io import open_survey
    from sitemap.registration.config import RegisterConfig
    from sitemap.registration.odometry_pass import odometry_pass
    from sitemap.synth import SynthConfig, make_survey

    truth = make_survey(tmp_path, SynthConfig(duration_s=1.3, sweep_period_s=0.1, columns=512, design_kml=False, seed=21))
    s = open_survey(tmp_path)
    cfg = RegisterConfig()
    run = odometry_pass(s, Odometry(cfg.odometry, s.config.min_range_m, s.config.max_range_m), cfg)
    assert len(run.times) == len(truth.times) and run.interpolated >= len(truth.times) // 2
    kf = run.keyframes
    T = truth.pose_enu_at(run.times[kf])
    got, kiss = [], []
    for k in range(1, len(kf)):
        true_rel = se3.inv(T[k - 1]) @ T[k]
        kiss.append(np.linalg.norm((se3.inv(true_rel) @ se3.inv(run.poses[kf[k - 1]]) @ run.poses[kf[k]])[:3, 3]))
        if run.refined[k] is not None:
            err = se3.inv(true_rel) @ run.refined[k]
            got.append((np.linalg.norm(err[:3, 3]), se3.angle_deg(err)))
    got = np.array(got)
    assert len(got) >= len(kf) - 3  # (the first step, before a motion prior, and the appended last may keep KISS-ICP's)
    assert np.sqrt(np.mean(got[:, 0] ** 2)) < 0.01 and got[:, 1].max() < 0.1
    assert np.sqrt(np.mean(got[:, 0] ** 2)) < 0.5 * np.sqrt(np.mean(np.square(kiss)))
