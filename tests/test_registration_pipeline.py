"""``register`` end to end on simulated surveys, against the simulator's ground truth.

Surveys are generated on the fly (seeded, so the numbers are reproducible); the long
ones are marked slow.
"""

from __future__ import annotations

import numpy as np
import pytest

from sitemap.io import open_survey
from sitemap.registration import register
from sitemap.synth import GpsFaults, SynthConfig, make_survey


def ate(result, truth) -> np.ndarray:
    """Per-sweep position error in ECEF (absolute: no alignment)."""
    idx = np.searchsorted(truth.times, result.trajectory.times)
    assert np.allclose(truth.times[idx], result.trajectory.times)
    return np.linalg.norm(result.trajectory.positions - truth.trajectory_ecef.positions[idx], axis=1)


def map_distance(result, truth) -> np.ndarray:
    enu = truth.world.frame.ecef_to_enu(result.map_ecef)
    return truth.world.distance_to_surface(enu)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.slow
def test_clean_rtk(tmp_path):
    truth = make_survey(tmp_path, SynthConfig(duration_s=40.0, sweep_period_s=0.5, columns=512, design_kml=False))
    res = register(open_survey(tmp_path))
    e = ate(res, truth)
    d = map_distance(res, truth)
    print(f"clean RTK: ATE RMSE {rms(e):.3f} m (max {e.max():.3f}), map RMS {rms(d):.3f} m over {d.size} points")
    assert rms(e) <= 0.05
    assert rms(d) <= 0.05
    assert res.report["gps"]["rejected_outliers"]["count"] == 0
    assert res.trajectory.frame == "ECEF" and len(res.trajectory) == len(truth.times)


@pytest.mark.slow
def test_decimated_1m_1s(tmp_path):
    """Sweeps 1 m and 1 s apart (a decimated survey): the same accuracy."""
    truth = make_survey(tmp_path, SynthConfig(duration_s=60.0, sweep_period_s=1.0, speed_m_s=1.0, columns=512, design_kml=False))
    res = register(open_survey(tmp_path))
    e = ate(res, truth)
    d = map_distance(res, truth)
    print(f"decimated 1 m/1 s: ATE RMSE {rms(e):.3f} m (max {e.max():.3f}), map RMS {rms(d):.3f} m")
    assert rms(e) <= 0.05
    assert rms(d) <= 0.05


@pytest.mark.slow
def test_gps_faults_paper(tmp_path):
    """A 15 s outage, 20 s of float RTK (sigma 0.3 m) and five 2-8 m multipath outliers
    reported as fixed, on one closed loop: the outliers are rejected, the outage bridged,
    the loop closed, and the wall is not doubled."""
    import shapely

    # Sweeps 1 s (1.25 m) apart: the decimated case, and half the sweeps of 0.5 s.
    truth = make_survey(tmp_path, SynthConfig(laps=1.0, sweep_period_s=1.0, columns=512, design_kml=False, faults=GpsFaults.paper()))
    res = register(open_survey(tmp_path))
    rep = res.report
    e = ate(res, truth)
    print(f"faults: ATE RMSE {rms(e):.3f} m (max {e.max():.3f}); rejected rows {rep['gps']['rejected_outliers']['rows']}, truth {truth.outlier_rows.tolist()}")
    assert rms(e) <= 0.10
    assert set(truth.outlier_rows.tolist()) == set(rep["gps"]["rejected_outliers"]["rows"])
    assert rep["gps"]["rejected_outliers"]["count"] == len(truth.outlier_rows) == 5
    outages = rep["gps"]["outages_bridged"]
    assert any(14.0 <= o["duration_s"] <= 16.5 for o in outages)
    assert rep["loops"]["accepted"] >= 1

    # No doubled walls: map points on the wall lie on its true faces.
    world = truth.world
    enu = world.frame.ecef_to_enu(res.map_ecef)
    wall = world.features["wall"]
    near = shapely.distance(wall.footprint, shapely.points(enu[:, :2])) < 0.5
    base = world.ground_height(enu[near, 0], enu[near, 1])
    up = enu[near, 2] - base
    on = np.flatnonzero(near)[(up > 0.3) & (up < wall.height - 0.3)]
    dist = world.distance_to_surface(enu[on])
    print(f"wall: {on.size} points, RMS {rms(dist):.3f} m, p95 {np.percentile(dist, 95):.3f} m")
    assert on.size > 300
    assert rms(dist) < 0.03 and np.percentile(dist, 95) < 0.06
    assert rms(map_distance(res, truth)) <= 0.05


# The directory and its bags decode to bit-identical sweeps and fixes (float32 x, y, z that
# are exact, float64 times, the same stamps), so with deterministic odometry the trajectories
# must agree exactly. KISS-ICP is deterministic only on one thread (its multithreaded ICP sums
# in a scheduling-dependent order, and a last-bit difference can flip its convergence test,
# 1e-4 in the step's twist, i.e. up to 0.006 deg a sweep), and its thread count is a static
# tbb::global_control set by the first KISS-ICP registration created in a process, so
# ``max_num_threads: 1`` is ignored once another test of this process has run KISS-ICP on
# all cores. (That was the flaky 0.017 deg.) Hence a fresh interpreter for these runs.
_SAME_TRAJECTORY = """
import sys
from pathlib import Path
import numpy as np
from sitemap.io.bagwrite import write_bag
from sitemap.io import open_survey
from sitemap.registration import RegisterConfig, register
src, out = Path(sys.argv[1]), Path(sys.argv[2])
cfg = RegisterConfig.model_validate({"odometry": {"max_num_threads": 1}, "loops": {"enabled": False}, "mapping": {"voxel_m": 0.2}})
res = {}
for kind in ("directory", "ros1", "ros2-sqlite3", "ros2-mcap"):
    path = src if kind == "directory" else write_bag(open_survey(src), out / ("s.bag" if kind == "ros1" else "s_" + kind), kind)
    t = register(open_survey(path), cfg).trajectory
    res[kind + "_times"], res[kind + "_poses"] = t.times, t.poses
np.savez(out / "trajectories.npz", **res)
"""


@pytest.fixture(scope="module")
def trajectories(tmp_path_factory) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Trajectories of one small survey read as a directory and as each kind of bag."""
    import subprocess
    import sys

    d = tmp_path_factory.mktemp("small")
    make_survey(d / "survey", SynthConfig(duration_s=5.0, sweep_period_s=0.5, beams=64, columns=512, design_kml=False))
    subprocess.run([sys.executable, "-c", _SAME_TRAJECTORY, str(d / "survey"), str(d)], check=True)
    z = np.load(d / "trajectories.npz")
    return {k: (z[k + "_times"], z[k + "_poses"]) for k in ("directory", "ros1", "ros2-sqlite3", "ros2-mcap")}


@pytest.mark.parametrize("kind", ["ros1", "ros2-sqlite3", "ros2-mcap"])
def test_directory_and_bags_give_the_same_trajectory(trajectories, kind):
    ref_t, ref = trajectories["directory"]
    got_t, got = trajectories[kind]
    assert len(ref) == 11
    assert np.allclose(got_t, ref_t, atol=1e-6, rtol=0)
    assert np.abs(got[:, :3, 3] - ref[:, :3, 3]).max() < 0.001  # the requirement: 1 mm
    # Identical input, deterministic odometry: the same poses to rounding, not merely 0.01 deg.
    # (||R1 - R2|| is the rotation angle in radians for small angles, sqrt(2) x; arccos of the
    # trace would lose half the digits.)
    assert np.linalg.norm(got[:, :3, :3] - ref[:, :3, :3], axis=(1, 2)).max() < 1e-9
    assert np.abs(got[:, :3, 3] - ref[:, :3, 3]).max() < 1e-9
