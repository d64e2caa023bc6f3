"""The survey simulator (sitemap.synth) against geometry and poses known independently of it."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer
from shapely.geometry import Point

from sitemap.synth import GpsFaults, SynthConfig, WorldConfig, build_world, load_truth, make_survey
from sitemap.synth.scans import write_scan

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_scans"
LLA_TO_ECEF = Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)


@pytest.fixture(scope="module")
def world():
    return build_world(WorldConfig())


@pytest.fixture(scope="module")
def small(world, tmp_path_factory):
    """A short raw survey (every sweep, PCD) with a time offset."""
    cfg = SynthConfig(duration_s=1.0, sweep_period_s=0.1, columns=512, scan_format="pcd", time_offset_s=0.3)
    out = tmp_path_factory.mktemp("small")
    return out, make_survey(out, cfg, world=world)


@pytest.fixture(scope="module")
def faulty(world, tmp_path_factory):
    """A 100 s survey with the paper's faults; few, narrow sweeps: the GPS is what is tested."""
    cfg = SynthConfig(duration_s=100.0, sweep_period_s=10.0, columns=32, beams=16, faults=GpsFaults.paper(100.0), design_kml=False)
    out = tmp_path_factory.mktemp("faulty")
    return out, make_survey(out, cfg, world=world)


def _gps_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _enu(world, ecef: np.ndarray) -> np.ndarray:
    return world.frame.ecef_to_enu(ecef)


# --- world -------------------------------------------------------------------------------


def test_world_is_deterministic_and_seeded(world):
    again = build_world(WorldConfig())
    other = build_world(WorldConfig(seed=1))
    xy = np.random.default_rng(5).uniform([-40, -30], [40, 30], (500, 2))
    np.testing.assert_array_equal(world.ground_height(xy[:, 0], xy[:, 1]), again.ground_height(xy[:, 0], xy[:, 1]))
    assert np.abs(world.ground_height(xy[:, 0], xy[:, 1]) - other.ground_height(xy[:, 0], xy[:, 1])).max() > 0.05


def test_pit_piles_and_objects_have_their_configured_geometry(world):
    cfg, f = world.config, world.features
    fl = cfg.pit_floor
    floor = world.ground_height(np.array([(fl.xmin + fl.xmax) / 2]), np.array([(fl.ymin + fl.ymax) / 2]))[0]
    rim_pts = np.asarray(f["pit"].buffer(0.3).exterior.coords)
    rim = np.median(world.ground_height(rim_pts[:, 0], rim_pts[:, 1]))
    assert abs((rim - floor) - cfg.pit_depth) < 0.15
    # Wall of the pit: a profile across the east wall is steeper than 20 deg (configured 40).
    x = np.linspace(fl.xmax + 0.3, fl.xmax + 2.5, 12)
    z = world.ground_height(x, np.full_like(x, (fl.ymin + fl.ymax) / 2))
    slope = math.degrees(math.atan(np.polyfit(x, z, 1)[0]))
    assert 20.0 < slope and abs(slope - cfg.pit_slope_deg) < 3.0
    for (poly, h), p in zip(f["piles"], cfg.piles):
        outside = np.asarray(poly.buffer(1.0).exterior.coords)
        base = np.median(world.ground_height(outside[:, 0], outside[:, 1]))
        top = world.ground_height(np.array([p.x]), np.array([p.y]))[0]
        assert abs(top - base - h) < 0.25
    # Objects stick out of the ground by their height; ground_height ignores them.
    fence = f["fence"]
    for px, py in fence.posts[::3]:
        g = world.ground_height(np.array([px]), np.array([py]))[0]
        t = world.top_height(np.array([px]), np.array([py]))[0]
        assert abs(t - g - fence.height) < 0.02
    wall_c = f["wall"].footprint.centroid
    g = world.ground_height(np.array([wall_c.x]), np.array([wall_c.y]))[0]
    assert abs(world.top_height(np.array([wall_c.x]), np.array([wall_c.y]))[0] - g - f["wall"].height) < 0.15
    px, py = f["poles"].xy[0]
    g = world.ground_height(np.array([px]), np.array([py]))[0]
    assert abs(world.top_height(np.array([px]), np.array([py]))[0] - g - f["poles"].height) < 0.02
    # Buildings, containers and the parked machine: boxes of their configured height; the top of
    # a stack is the sum of its boxes.
    for b in f["blocks"]:
        c = b.footprint.centroid
        ring = np.asarray(b.footprint.exterior.coords)
        base = world.ground_height(ring[:, 0], ring[:, 1]).min()
        top = world.top_height(np.array([c.x]), np.array([c.y]))[0]
        assert top - base >= b.height - 0.02
        assert world.ground_height(np.array([c.x]), np.array([c.y]))[0] < top - 1.0  # not soil
    stacked = [b for b in cfg.blocks if b.z_base > 0 and b.kind == "container"][0]
    ring = np.asarray([p for p in f["blocks"] if p.height > 5.0 and p.kind == "container"][0].footprint.exterior.coords)
    base = world.ground_height(ring[:, 0], ring[:, 1]).min()
    assert world.top_height(np.array([stacked.x]), np.array([stacked.y]))[0] - base == pytest.approx(5.2, abs=0.01)
    # Unsigned distance: a point 1 m above flat ground is 1 m from the surface.
    dc = f["design"]["dig"].centroid
    g = world.ground_height(np.array([dc.x]), np.array([dc.y]))[0]
    assert world.distance_to_surface(np.array([[dc.x, dc.y, g + 1.0]]))[0] == pytest.approx(1.0, abs=0.01)


def test_design_area_is_flat_open_and_paper_sized(world):
    d = world.features["design"]
    dig = d["dig"]
    minx, miny, maxx, maxy = dig.bounds
    assert (maxx - minx, maxy - miny) == pytest.approx((15.6, 11.5))
    # A flat open area of at least 20 m x 15 m around the dig area (the fence just outside it).
    big = dig.buffer(2.2, join_style="mitre")
    assert (big.bounds[2] - big.bounds[0]) >= 20 and (big.bounds[3] - big.bounds[1]) >= 15
    X, Y = np.meshgrid(np.linspace(big.bounds[0], big.bounds[2], 50), np.linspace(big.bounds[1], big.bounds[3], 40))
    Z = world.ground_height(X, Y)
    A = np.column_stack([X.ravel(), Y.ravel(), np.ones(X.size)])
    resid = Z.ravel() - A @ np.linalg.lstsq(A, Z.ravel(), rcond=None)[0]
    assert np.abs(resid).max() < 0.02  # a plane (the gentle site slope), nothing on it
    np.testing.assert_allclose(world.top_height(X, Y), Z, atol=1e-5)  # float32 ray casting
    obstacles = [world.features["pit"], world.features["wall"].footprint, world.features["fence"].line]
    obstacles += [p for p, _ in world.features["piles"]] + [Point(p).buffer(0.1) for p in world.features["poles"].xy]
    assert all(not big.intersects(o) for o in obstacles)
    # The dump within reach of the pit, with standing room and room for the cut: a stand whose
    # front zone digs the dig area's edge stands clear of it, its dump zones reach it, and it
    # holds the cut at the planner's dump-room height with margin.
    from planning.config import PlannerConfig
    from sitemap.machine import MachineProfile

    m = MachineProfile()
    front = min((z for z in m.zones if z.dig), key=lambda z: abs(z.angle_min + z.angle_max))
    gap = d["dump"].distance(dig)
    assert m.footprint.length / 2 + m.footprint.margin + front.r_min < gap < front.r_min + max(z.r_max for z in m.zones if z.dump)
    assert d["dump"].area * PlannerConfig().dump_room_height_m > 1.25 * dig.area * d["dig_depth"]
    assert world.features["fence"].line.distance(dig) < 5.0  # the fence runs along one side


# --- vehicle -----------------------------------------------------------------------------


def test_sensor_follows_a_closed_loop_clear_of_obstacles(world):
    from sitemap.synth.survey import survey_motion

    cfg = SynthConfig()
    motion = survey_motion(cfg, world)
    period = motion.loop_duration()
    t = np.linspace(0.0, period, 2001)
    T = motion.sensor_poses(t)
    p = T[:, :3, 3]
    # Back at the start, same heading: the loop is closed.
    np.testing.assert_allclose(T[-1], T[0], atol=1e-6)
    # The vehicle drives at constant speed; the sensor (0.5 m ahead, 2 m up) sways a little on top.
    base = motion.vehicle_poses(t)[:, :2, 3]
    assert np.allclose(np.linalg.norm(np.diff(base, axis=0), axis=1) / np.diff(t), cfg.speed_m_s, rtol=1e-3)
    assert np.allclose(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) / np.diff(t), cfg.speed_m_s, rtol=0.1)
    # About 2 m above the ground, roll/pitch following the (gentle) terrain, realistic yaw rate.
    above = p[:, 2] - world.ground_height(p[:, 0], p[:, 1])
    assert np.all(np.abs(above - 2.0) < 0.15)
    up = T[:, :3, 2]
    tilt = np.degrees(np.arccos(np.clip(up[:, 2], -1, 1)))
    assert tilt.max() < 10.0 and tilt.max() > 0.5
    yaw = np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0]))
    assert np.abs(np.diff(yaw) / np.diff(t)).max() < 0.5
    assert abs(yaw[-1] - yaw[0]) == pytest.approx(2 * np.pi, abs=1e-3)  # one turn round the site
    # Clear of everything it could hit, with half the vehicle width to spare.
    from shapely.geometry import LineString

    path = LineString(p[:, :2])
    f = world.features
    for g in [f["pit"], f["wall"].footprint, f["fence"].line] + [q for q, _ in f["piles"]] + [Point(q) for q in f["poles"].xy]:
        assert path.distance(g) > 2.5
    # It passes near the wall twice (two separate stretches of the loop within 10 m).
    near = np.array([Point(q).distance(f["wall"].footprint) < 10.0 for q in p[:, :2]])
    runs = np.count_nonzero(np.diff(near.astype(int)) == 1) + int(near[0])
    assert runs >= 2


# --- survey files ------------------------------------------------------------------------


def test_same_seed_same_files_other_seed_other_files(world, tmp_path):
    cfg = SynthConfig(duration_s=0.5, sweep_period_s=0.5, columns=128, beams=32, scan_format="laz")
    a, b = tmp_path / "a", tmp_path / "b"
    make_survey(a, cfg, world=world)
    make_survey(b, cfg, world=world)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) >= 8
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    c = tmp_path / "c"
    make_survey(c, cfg.model_copy(update={"seed": 1}), world=world)
    assert (a / "gps.csv").read_bytes() != (c / "gps.csv").read_bytes()
    scan = sorted((a / "scans").iterdir())[0].name
    assert (a / "scans" / scan).read_bytes() != (c / "scans" / scan).read_bytes()


def test_survey_directory_layout(small):
    out, truth = small
    names = sorted(p.name for p in (out / "scans").iterdir())
    assert names == [f"{t:.3f}.pcd" for t in truth.times]
    assert len(names) == 11 and names[1] == "1718000000.100.pcd"
    import yaml

    sy = yaml.safe_load((out / "survey.yaml").read_text())
    assert sy == {"lever_arm": [-0.4, 0.25, 0.6], "time_offset_s": 0.3, "min_range_m": 0.5, "max_range_m": 60.0}
    assert not (out / "timestamps.txt").exists()
    rows = (out / "truth" / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "time,x,y,z,qx,qy,qz,qw" and len(rows) == 12
    assert _gps_rows(out / "gps.csv")[0].keys() == {"time", "lat", "lon", "alt", "std_east", "std_north", "std_up", "fix"}


def test_timestamps_file_and_scans_without_point_time(world, tmp_path):
    cfg = SynthConfig(duration_s=1.0, sweep_period_s=0.5, columns=64, beams=16, scan_format="pcd-ascii", per_point_time=False, timestamps_txt=True)
    truth = make_survey(tmp_path, cfg, world=world)
    lines = (tmp_path / "timestamps.txt").read_text().split()
    np.testing.assert_allclose([float(v) for v in lines], [1718000000.0, 1718000000.5, 1718000001.0], atol=1e-9)
    assert [p.name for p in sorted((tmp_path / "scans").iterdir())] == [f"{t:.3f}.pcd" for t in truth.times]
    fields, arr = _read_pcd(sorted((tmp_path / "scans").iterdir())[0])
    assert fields == ["x", "y", "z", "intensity"] and arr.shape[0] > 100
    assert b"DATA ascii" in sorted((tmp_path / "scans").iterdir())[0].read_bytes()[:400]


def test_truth_trajectory_csv_is_the_ecef_pose(small, world):
    out, truth = small
    data = np.loadtxt(out / "truth" / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], truth.times, atol=1e-6)
    from scipy.spatial.transform import Rotation

    # Independently: ECEF of the ENU positions via pyproj's geodetic round trip.
    lat, lon, h = world.frame.enu_to_lla(truth.poses_enu[:, :3, 3])
    x, y, z = LLA_TO_ECEF.transform(lon, lat, h)
    np.testing.assert_allclose(data[:, 1:4], np.column_stack([x, y, z]), atol=1e-4)
    R = Rotation.from_quat(data[:, 4:8]).as_matrix()
    np.testing.assert_allclose(R, truth.trajectory_ecef.poses[:, :3, :3], atol=1e-8)
    # Rotating the sensor's z axis into ECEF gives (nearly) the local up direction.
    up = np.column_stack([x, y, z]) / np.linalg.norm(np.column_stack([x, y, z]), axis=1, keepdims=True)
    assert np.all(np.einsum("ni,ni->n", R[:, :, 2], up) > math.cos(math.radians(12)))


def test_gps_antenna_is_pose_plus_lever_arm(small, world):
    out, truth = small
    rows = _gps_rows(out / "gps.csv")
    gt = np.loadtxt(out / "truth" / "gps_truth.csv", delimiter=",", skiprows=1)
    assert len(rows) == gt.shape[0] == truth.gps_truth.shape[0]
    t_gps = np.array([float(r["time"]) for r in rows])
    np.testing.assert_allclose(gt[:, 0], t_gps, atol=1e-6)
    # GPS covers the sweeps with a margin, 5 Hz on the receiver clock.
    assert np.allclose(np.diff(t_gps), 0.2, atol=1e-6)
    assert t_gps[0] + 0.3 < truth.times[0] and t_gps[-1] + 0.3 > truth.times[-1] + 0.1
    # The antenna at scan-clock time t_gps + offset is the true sensor pose (+) lever arm, in ECEF.
    T = truth.pose_ecef_at(t_gps + 0.3)
    arm = np.array([-0.4, 0.25, 0.6, 1.0])
    np.testing.assert_allclose(gt[:, 1:4], (T @ arm)[:, :3], atol=1e-5)
    assert np.linalg.norm(gt[:, 1:4] - T[:, :3, 3], axis=1) == pytest.approx(np.linalg.norm(arm[:3]), abs=1e-5)
    # The reported positions (pyproj LLA -> ECEF) scatter around the truth with the reported std.
    lat = np.array([float(r["lat"]) for r in rows])
    lon = np.array([float(r["lon"]) for r in rows])
    alt = np.array([float(r["alt"]) for r in rows])
    x, y, z = LLA_TO_ECEF.transform(lon, lat, alt)
    err = _enu(world, np.column_stack([x, y, z])) - _enu(world, gt[:, 1:4])
    assert {r["fix"] for r in rows} == {"4"} and {r["std_up"] for r in rows} == {"0.0400"}
    assert np.all(np.abs(err) < 4 * np.array([0.02, 0.02, 0.04]))


def test_gps_noise_has_the_configured_std(world):
    from sitemap.synth.gps import simulate_gps

    t = np.arange(0, 2000.0, 0.2)
    rep, std, fix, outl = simulate_gps(t, np.zeros((t.size, 3)), (0.02, 0.02, 0.04), None, np.random.default_rng(0))
    np.testing.assert_allclose(rep.std(axis=0), [0.02, 0.02, 0.04], rtol=0.05)
    assert np.all(fix == 4) and not outl.any()


def test_gps_faults_are_where_configured(faulty, world):
    out, truth = faulty
    f = GpsFaults.paper(100.0)
    rows = _gps_rows(out / "gps.csv")
    gt = np.loadtxt(out / "truth" / "gps_truth.csv", delimiter=",", skiprows=1)
    t = np.array([float(r["time"]) for r in rows]) - truth.start_time
    fix = np.array([int(r["fix"]) for r in rows])
    o0, od = f.outage
    in_out = (t >= o0 - 1e-6) & (t < o0 + od - 1e-6)
    assert od == 15.0 and in_out.sum() == 75
    assert np.all(fix[in_out] == 0) and np.all(fix[~in_out] > 0)
    assert all(r["lat"] == r["lon"] == r["alt"] == "" for r, m in zip(rows, in_out) if m)
    f0, fd, sigma = f.float_period
    in_float = (t >= f0 - 1e-6) & (t < f0 + fd - 1e-6)
    assert fd == 20.0 and sigma == 0.3 and np.all(fix[in_float] == 2) and np.all(fix[~in_float & ~in_out] == 4)
    assert {float(r["std_east"]) for r, m in zip(rows, in_float) if m} == {0.3}
    ok = ~in_out
    lat = np.array([float(r["lat"]) for r, m in zip(rows, ok) if m])
    lon = np.array([float(r["lon"]) for r, m in zip(rows, ok) if m])
    alt = np.array([float(r["alt"]) for r, m in zip(rows, ok) if m])
    x, y, z = LLA_TO_ECEF.transform(lon, lat, alt)
    err = np.full((len(rows), 3), np.nan)
    err[ok] = _enu(world, np.column_stack([x, y, z])) - _enu(world, gt[ok, 1:4])
    # Float period: a true error of about sigma (slowly wandering, so loosely).
    rms = np.sqrt(np.mean(err[in_float] ** 2))
    assert 0.1 < rms < 0.6
    # Five outliers of 2-8 m reported as fixed RTK with the usual small std, listed in the truth.
    outl = truth.outlier_rows
    assert outl.size == 5 and np.array_equal(np.flatnonzero(gt[:, 5] > 0), outl)
    mag = np.linalg.norm(err[outl], axis=1)
    assert np.all((mag >= 2.0) & (mag <= 8.0))
    assert np.all(fix[outl] == 4) and all(float(rows[i]["std_east"]) == 0.02 for i in outl)
    clean = (fix == 4) & ~np.isin(np.arange(len(rows)), outl)
    assert np.linalg.norm(err[clean], axis=1).max() < 0.25


def test_gps_faults_paper_preset():
    f = GpsFaults.paper()
    assert f.outage[1] == 15.0 and f.float_period[1:] == (20.0, 0.3) and f.outliers == (5, 2.0, 8.0)
    with pytest.raises(ValueError):
        GpsFaults.paper(30.0)


# --- LiDAR -------------------------------------------------------------------------------


def _read_pcd(path: Path) -> tuple[list[str], np.ndarray]:
    """Minimal PCD reader for float32 binary/ascii files (independent of the writer)."""
    raw = path.read_bytes()
    head, pos = {}, 0
    while True:
        end = raw.index(b"\n", pos)
        line = raw[pos:end].decode()
        pos = end + 1
        if line.startswith("#"):
            continue
        key, *vals = line.split()
        head[key] = vals
        if key == "DATA":
            break
    fields, n = head["FIELDS"], int(head["POINTS"][0])
    if head["DATA"][0] == "ascii":
        arr = np.loadtxt(raw[pos:].decode().splitlines(), dtype=np.float32).reshape(n, len(fields))
    else:
        arr = np.frombuffer(raw[pos:], dtype="<f4").reshape(n, len(fields))
    return fields, arr


def test_scan_points_lie_on_the_mesh_with_true_per_point_poses(small):
    out, truth = small
    cfg = truth.config
    for path, t0 in list(zip(sorted((out / "scans").iterdir()), truth.times))[::3]:
        fields, arr = _read_pcd(path)
        assert fields == ["x", "y", "z", "intensity", "time"]
        pts = arr[:, :3].astype(np.float64)
        tt = arr[:, 4].astype(np.float64)
        assert tt.min() >= 0.0 and tt.max() < 1.0 / cfg.rotation_hz
        assert 0.25 * cfg.beams * cfg.columns < len(pts) < 0.6 * cfg.beams * cfg.columns
        # The vehicle body shadows the ground under and around it: no return from there.
        v = cfg.vehicle
        ox, oy, oz = v.sensor_offset
        under = (np.abs(pts[:, 0] + ox) < v.body_length_m / 2) & (np.abs(pts[:, 1] + oy) < v.body_width_m / 2)
        assert not under.any()
        lateral = np.abs(pts[:, 0] + ox) < v.body_length_m / 2
        shadow = v.body_width_m / 2 * oz / (oz - v.body_height_m)  # roof edge projected to the ground
        assert np.abs(pts[lateral & (pts[:, 2] < -1.5), 1]).min() > 0.95 * shadow
        r = np.linalg.norm(pts, axis=1)
        assert r.min() >= cfg.min_range_m and r.max() <= cfg.max_range_m + 0.1
        # Column order: azimuth grows with the point's firing time, one turn per rotation.
        az = np.mod(np.arctan2(pts[:, 1], pts[:, 0]), 2 * np.pi)
        np.testing.assert_allclose(az, 2 * np.pi * tt * cfg.rotation_hz, atol=2e-3)
        # Vertical angles are the 128 beams uniform in +-45 deg.
        el = np.degrees(np.arcsin(pts[:, 2] / r))
        beam = (el + 45.0) / (90.0 / (cfg.beams - 1))
        assert np.abs(beam - np.round(beam)).max() < 1e-3
        d = truth.world.distance_to_surface(truth.points_enu(pts, t0, tt))
        assert np.sqrt(np.mean(d**2)) < cfg.range_noise_m
        assert np.percentile(d, 99) < 4 * cfg.range_noise_m


def test_points_are_raw_in_the_sensor_frame_at_their_firing_time(world):
    """Noise-free sweep from a sensor rushing at the wall: exact with per-point poses, skewed without."""
    from sitemap.synth.lidar import LidarConfig, cast_sweep

    cfg = LidarConfig(columns=512, range_noise_m=0.0, dropout=0.0)
    wall = world.features["wall"].footprint.centroid
    g = world.ground_height(np.array([wall.x]), np.array([wall.y - 6.0]))[0]

    def poses(t):
        T = np.repeat(np.eye(4)[None], len(t), axis=0)
        T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = wall.x, wall.y - 6.0 + 5.0 * t, g + 2.0  # 5 m/s north
        return T

    sw = cast_sweep(world.scene(), poses, 0.0, 0.0, cfg, np.random.default_rng(0))
    on_wall = sw.labels == next(k for k, v in world.geometry_labels().items() if v == "wall")
    assert on_wall.sum() > 500
    T = poses(sw.times)
    exact = np.einsum("nij,nj->ni", T[:, :3, :3], sw.points) + T[:, :3, 3]
    assert world.distance_to_surface(exact).max() < 1e-3
    T0 = poses(np.zeros(1))[0]
    skewed = sw.points[on_wall] + T0[:3, 3]
    # Later columns were fired closer to the wall: with the first pose each point floats off the
    # wall by the distance the sensor had moved when it was fired (5 m/s x its time).
    high = skewed[:, 2] > g + 0.5  # clear of the ground, so the wall is the nearest surface
    d = world.distance_to_surface(skewed[high])
    assert d.max() > 0.1
    np.testing.assert_allclose(d, 5.0 * sw.times[on_wall][high], atol=2e-3)


def test_range_noise_and_dropout_statistics(world):
    """Cast one sweep from a known pose at flat ground: range errors ~ N(0, 1.5 cm), ~5 % dropped."""
    from sitemap.synth.lidar import LidarConfig, cast_sweep

    cfg = LidarConfig(columns=256)
    dc = world.features["design"]["dig"].centroid
    g = world.ground_height(np.array([dc.x]), np.array([dc.y]))[0]
    pose = np.eye(4)
    pose[:3, 3] = [dc.x, dc.y, g + 2.0]
    sw = cast_sweep(world.scene(), lambda t: np.repeat(pose[None], len(t), axis=0), 0.0, 0.0, cfg, np.random.default_rng(3))
    noiseless = cast_sweep(
        world.scene(),
        lambda t: np.repeat(pose[None], len(t), axis=0),
        0.0,
        0.0,
        cfg.model_copy(update={"range_noise_m": 0.0, "dropout": 0.0}),
        np.random.default_rng(3),
    )
    # Exact ranges by intersecting each beam with the ground right below (flat: a plane with the
    # site's gentle slope), solved by Newton steps on z(ray) - ground(xy(ray)) = 0.
    near = np.linalg.norm(sw.points, axis=1) < 6.0
    p = sw.points[near]
    u = p / np.linalg.norm(p, axis=1, keepdims=True)
    ok = u[:, 2] < -0.3
    uo = u[ok]
    r_true = 2.0 / -uo[:, 2]
    for _ in range(5):
        q = pose[:3, 3] + r_true[:, None] * uo
        r_true -= (q[:, 2] - world.ground_height(q[:, 0], q[:, 1])) / uo[:, 2]
    err = np.linalg.norm(p[ok], axis=1) - r_true
    assert abs(err.mean()) < 0.003 and err.std() == pytest.approx(0.015, rel=0.15)
    assert len(sw.points) / len(noiseless.points) == pytest.approx(0.95, abs=0.02)


@pytest.mark.parametrize("fmt", ["pcd", "pcd-ascii", "ply", "las", "laz", "bin"])
def test_scan_files_round_trip(tmp_path, fmt):
    import laspy
    import open3d as o3d

    rng = np.random.default_rng(0)
    pts = rng.uniform(-50, 50, (1000, 3))
    inten = rng.uniform(0, 1, 1000).astype(np.float32)
    tt = np.sort(rng.uniform(0, 0.1, 1000))
    ext = {"pcd-ascii": "pcd"}.get(fmt, fmt)
    path = tmp_path / f"1718000000.100.{ext}"
    write_scan(path, fmt, pts, inten, tt, 1718000000.1)
    if fmt.startswith("pcd"):
        fields, arr = _read_pcd(path)
        assert fields == ["x", "y", "z", "intensity", "time"]
        np.testing.assert_array_equal(arr[:, :3], pts.astype(np.float32))
        np.testing.assert_array_equal(arr[:, 4], tt.astype(np.float32))
        pc = o3d.t.io.read_point_cloud(str(path))  # a third-party reader agrees
        np.testing.assert_array_equal(pc.point.positions.numpy(), pts.astype(np.float32))
    elif fmt == "ply":
        pc = o3d.t.io.read_point_cloud(str(path))
        np.testing.assert_array_equal(pc.point.positions.numpy(), pts.astype(np.float32))
        np.testing.assert_array_equal(pc.point["time"].numpy().ravel(), tt.astype(np.float32))
        np.testing.assert_array_equal(pc.point["intensity"].numpy().ravel(), inten)
    elif fmt in ("las", "laz"):
        las = laspy.read(path)
        assert las.header.version == "1.4" and (fmt == "laz") == las.header.are_points_compressed
        xyz = np.column_stack([las.x, las.y, las.z])
        assert np.abs(xyz - pts).max() <= 0.0005 + 1e-9
        np.testing.assert_array_equal(np.asarray(las.time), tt.astype(np.float32))
        np.testing.assert_allclose(np.asarray(las.gps_time), 1718000000.1 + tt, atol=1e-6)
        assert np.abs(las.intensity / 65535.0 - inten).max() <= 0.5 / 255 + 1e-6
    else:
        arr = np.fromfile(path, dtype="<f4").reshape(-1, 4)
        np.testing.assert_array_equal(arr[:, :3], pts.astype(np.float32))
        np.testing.assert_array_equal(arr[:, 3], inten)


# --- design.kml --------------------------------------------------------------------------


def test_design_kml_is_google_earth_style_with_the_roles(small, world):
    import defusedxml.ElementTree as ET

    out, _ = small
    text = (out / "design.kml").read_text()
    assert text.startswith('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"')
    assert "\t<StyleMap id=" in text and "<tessellate>1</tessellate>" in text
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    root = ET.fromstring(text.encode())
    found: dict[str, list] = {}
    for folder in [root.find("k:Document", ns), *root.iter("{http://www.opengis.net/kml/2.2}Folder")]:
        fname = folder.findtext("k:name", default="", namespaces=ns).lower()
        for pm in folder.findall("k:Placemark", ns):
            name = pm.findtext("k:name", namespaces=ns)
            role = next((r for r in ("dig", "dump", "neutral", "nogo", "obstacle") if name.lower().startswith(r) or fname == r), "point")
            coords = pm.find(".//k:coordinates", ns).text
            assert coords.strip() and ("\n" in coords or role == "point")
            if role != "point":
                assert coords.rstrip("\n\t").endswith(" ")  # trailing space, as Google Earth writes
            ll = np.array([[float(v) for v in c.split(",")] for c in coords.split()])
            found.setdefault(role, []).append((name, ll))
    assert set(found) == {"dig", "dump", "neutral", "nogo", "obstacle", "point"}
    assert found["dig"][0][0] == "dig depth=1.0"
    # Back to ENU with pyproj (altitude 0 = clamped to ground; horizontal position is what counts).
    lonlat = found["dig"][0][1]
    enu = world.frame.ecef_to_enu(np.column_stack(LLA_TO_ECEF.transform(lonlat[:, 0], lonlat[:, 1], np.full(len(lonlat), world.frame.h))))
    from shapely.geometry import Polygon

    dig = Polygon(enu[:, :2])
    assert dig.area == pytest.approx(15.6 * 11.5, rel=1e-4)
    assert dig.symmetric_difference(world.features["design"]["dig"]).area < 0.01
    assert np.all(lonlat[:, 2] == 0.0)
    line = found["obstacle"][0][1]
    assert line.shape[0] == 2


# --- command line ------------------------------------------------------------------------


def test_cli_writes_refuses_to_overwrite_and_forces(tmp_path):
    from typer.testing import CliRunner

    from pipelines.cli import app

    out = tmp_path / "survey"
    args = ["synth", str(out), "--duration", "1", "--columns", "64", "--sweep-period", "0.5", "--format", "ply", "-q"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (out / "scans").iterdir()) == ["1718000000.000.ply", "1718000000.500.ply", "1718000001.000.ply"]
    before = (out / "gps.csv").read_bytes()
    res = CliRunner().invoke(app, args)
    assert res.exit_code != 0 and "not empty" in res.output and len(res.output.strip().splitlines()) == 1
    res = CliRunner().invoke(app, [*args, "--force", "--seed", "3"])
    assert res.exit_code == 0, res.output
    assert (out / "gps.csv").read_bytes() != before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dirs left behind
    res = CliRunner().invoke(app, ["synth", str(tmp_path / "x"), "--duration", "20", "--faults", "paper", "-q"])
    assert res.exit_code != 0 and "60 s" in res.output and not (tmp_path / "x").exists()


# --- the shipped sample ------------------------------------------------------------------


def test_sample_survey_is_small_and_regenerable_from_its_truth():
    if not (SAMPLE / "truth" / "world.json").exists():
        pytest.skip("sample_scans/ not generated yet")
    size = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert size < 20e6
    truth = load_truth(SAMPLE)
    assert truth.config.faults is None
    data = np.loadtxt(SAMPLE / "truth" / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 1:4], truth.trajectory_ecef.positions, atol=1e-5)
    scans = sorted((SAMPLE / "scans").iterdir())
    assert [f"{t:.3f}.laz" for t in truth.times] == [p.name for p in scans]
    # One closed loop: the last sweep is where the first was.
    p = truth.poses_enu[:, :3, 3]
    assert np.linalg.norm(p[-1] - p[0]) < truth.config.speed_m_s * truth.config.sweep_period_s
    import laspy

    las = laspy.read(scans[len(scans) // 2])
    pts = np.column_stack([las.x, las.y, las.z])
    d = truth.world.distance_to_surface(truth.points_enu(pts, truth.times[len(scans) // 2], np.asarray(las.time, dtype=np.float64)))
    assert np.sqrt(np.mean(d**2)) < 0.015
