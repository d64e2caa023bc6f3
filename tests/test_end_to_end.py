"""The main job end to end: `sitemap run` on the shipped sample survey and its design KML,
checked against the simulator's ground truth (not against the pipeline's own numbers).

The run stops after plan: the excavate stage is tested on generated sites with known
volumes (tests/test_local_planner.py), and on the sample it costs two CPU minutes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import laspy
import numpy as np
import pytest
from shapely.geometry import Point
from shapely.ops import unary_union

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_scans"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("e2e") / "site"
    cmd = [sys.executable, "-m", "pipelines.cli", "run", str(SAMPLE), str(SAMPLE / "design.kml"), "--site", str(out), "--quiet", "--until", "plan"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def truth():
    from sitemap.synth import load_truth

    return load_truth(SAMPLE)


def test_every_stage_wrote_its_files(site: Path) -> None:
    for name in [
        "map.laz",
        "trajectory.csv",
        "register_report.json",
        "terrain.tif",
        "site.tif",
        "plan/plan.json",
        "plan/plan.geojson",
        "plan/plan.kml",
        "plan/plan.png",
    ]:
        assert (site / name).stat().st_size > 0, name


def test_trajectory_and_map_match_truth(site: Path, truth) -> None:
    est = np.loadtxt(site / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(est[:, 0], truth.times, atol=1e-6)
    ate = np.sqrt(np.mean(np.sum((est[:, 1:4] - truth.trajectory_ecef.positions) ** 2, axis=1)))
    assert ate <= 0.05, f"ATE {ate:.3f} m"
    las = laspy.read(site / "map.laz")
    xyz = np.column_stack([las.x, las.y, las.z])[:: max(1, len(las.x) // 200_000)]
    d = truth.world.distance_to_surface(truth.world.frame.ecef_to_enu(xyz))
    assert np.sqrt(np.mean(d**2)) <= 0.05


def test_cut_volume_is_the_designed_pit(site: Path) -> None:
    report = json.loads((site / "layers_report.json").read_text())
    [dig] = report["dig"]
    # design.kml digs 15.6 m x 11.5 m to 1.0 m below today's ground: 179.4 m³.
    assert dig["cut_volume_m3"] == pytest.approx(15.6 * 11.5 * 1.0, rel=0.01)


def test_plan_covers_the_dig_area_and_keeps_clear_of_the_fence(site: Path, truth) -> None:
    from planning.workspace import dig_zone_polygon, footprint_polygon
    from sitemap.machine import MachineProfile

    plan = json.loads((site / "plan" / "plan.json").read_text())
    machine = MachineProfile()
    poses = plan["base_poses"]
    assert poses
    frame = truth.world.frame
    dig = truth.world.features["design"]["dig"]
    fence = truth.world.features["fence"][0]
    zones, feet = [], []
    for p in poses:
        e, n, _ = frame.lla_to_enu(np.array([p["lat_deg"]]), np.array([p["lon_deg"]]), np.array([p["height_ellipsoidal_m"]]))[0]
        yaw_enu = math.radians(90.0 - p["heading_true_deg"])  # true heading (from north, clockwise) -> ENU yaw
        zones.append(dig_zone_polygon(machine, e, n, yaw_enu))
        feet.append(footprint_polygon(machine, e, n, yaw_enu, margin=False))
    covered = unary_union(zones).intersection(dig).area / dig.area
    assert covered >= 0.99, covered
    assert all(not f.intersects(fence) for f in feet)
    # Each pose stands on surveyed ground of the site, inside the simulated world.
    xmin, ymin, xmax, ymax = truth.world.features["bounds"]
    assert all(xmin <= f.centroid.x <= xmax and ymin <= f.centroid.y <= ymax for f in feet)
    assert not any(Point(f.centroid.x, f.centroid.y).within(truth.world.features["pit"]) for f in feet)


def test_navigation_paths_avoid_the_fence_and_the_dug_lane(site: Path, truth) -> None:
    """Every leg of paths.json, in the simulator's frame: the footprint (with margin) never
    touches the fence, and (without margin, up to the 0.15 m crest tolerance) never stands
    on design ground an earlier stand dug and no later stand reaches."""
    import shapely
    from pyproj import CRS

    from planning.io.plan_json import lonlat, true_headings_deg
    from planning.workspace import footprint_polygon, points_in_dig_zones
    from sitemap.machine import MachineProfile

    machine = MachineProfile()
    plan = json.loads((site / "plan" / "plan.json").read_text())
    paths = json.loads((site / "plan" / "paths.json").read_text())
    assert plan["paths"]["file"] == "paths.json" and all(leg["solved"] for leg in paths["legs"])
    crs = CRS.from_wkt(plan["site"]["crs"]["wkt"])
    frame = truth.world.frame
    h = float(np.mean([p["height_ellipsoidal_m"] for p in plan["base_poses"]]))

    def to_enu(x, y, yaw):
        lon, lat = lonlat(crs, np.asarray(x), np.asarray(y))
        hd = true_headings_deg(crs, np.asarray(x), np.asarray(y), np.asarray(yaw))
        enu = frame.lla_to_enu(lat, lon, np.full(len(lat), h))
        return enu[:, 0], enu[:, 1], np.radians(90.0 - hd)

    pe, pn, pyaw = to_enu([p["x_m"] for p in plan["base_poses"]], [p["y_m"] for p in plan["base_poses"]], [p["yaw_rad"] for p in plan["base_poses"]])
    dig = truth.world.features["design"]["dig"]
    fence = truth.world.features["fence"][0]
    x0, y0, x1, y1 = dig.bounds
    gx, gy = np.meshgrid(np.arange(x0, x1, 0.1), np.arange(y0, y1, 0.1))
    inside = shapely.contains_xy(dig, gx.ravel(), gy.ravel())
    gx, gy = gx.ravel()[inside], gy.ravel()[inside]
    reach = np.array([points_in_dig_zones(machine, e, n, a, gx, gy) for e, n, a in zip(pe, pn, pyaw)])
    last = np.where(reach.any(axis=0), len(pe) - 1 - np.argmax(reach[::-1], axis=0), -1)
    for leg in paths["legs"]:
        s = leg["states"]
        e, n, a = to_enu([q["x_m"] for q in s], [q["y_m"] for q in s], [q["yaw_rad"] for q in s])
        dug = (last >= 0) & (last < leg["to"])
        for ei, ni, ai in zip(e, n, a):
            assert not footprint_polygon(machine, ei, ni, ai, margin=True).intersects(fence)
            foot = footprint_polygon(machine, ei, ni, ai, margin=False).buffer(-0.15)
            assert not shapely.contains_xy(foot, gx[dug], gy[dug]).any()
