"""Plan files: plan.json against its schema, round trip, geodesy of the poses, GeoJSON/KML/PNG."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from affine import Affine
from defusedxml import ElementTree
from pyproj import CRS
from shapely.geometry import box, shape

from planning.config import PlannerConfig
from planning.io.plan_geojson import plan_to_geojson, write_plan_geojson
from planning.io.plan_json import from_json, plan_to_dict, sample_heights, to_json, validate, write_plan_json
from planning.io.plan_kml import write_plan_kml
from planning.io.plan_png import write_plan_png
from planning.plan import Area, BasePose, Cell, Lane, Plan, PlanMetrics
from planning.schema import plan_schema
from sitemap.errors import SitemapError
from sitemap.georef import ecef_to_lla
from sitemap.machine import MachineProfile

# On UTM 32N's central meridian (9 deg E) grid north is true north: known headings.
E0, N0 = 500000.0, 5247000.0
KML_NS = {"k": "http://www.opengis.net/kml/2.2"}


def hand_plan() -> Plan:
    """Two cells of a 30 m x 20 m area, one lane each, four poses; the second lane is flipped."""
    poly = box(E0, N0, E0 + 30, N0 + 20)
    p = Plan(crs=CRS.from_epsg(32632), grid_transform=Affine(0.5, 0, E0 - 10, 0, -0.5, N0 + 30), grid_shape=(80, 100), machine=MachineProfile())
    p.areas = [Area(0, poly, 0.0, 0.0, [0, 1], (E0, N0), {"c_ax": 0.0, "L_p": 40.0, "N_w": 4.0, "A_c": 600.0}, [(E0, N0), (E0 + 30, N0)])]
    p.cells = [
        Cell(0, 0, box(E0, N0, E0 + 30, N0 + 10), [(E0, N0), (E0 + 30, N0), (E0 + 30, N0 + 10), (E0, N0 + 10)], 0),
        Cell(1, 0, box(E0, N0 + 10, E0 + 30, N0 + 20), [(E0, N0 + 10), (E0 + 30, N0 + 10), (E0 + 30, N0 + 20), (E0, N0 + 20)], 1),
    ]
    p.lanes = [
        Lane(0, 0, 0, (E0, N0 + 5), (E0 + 30, N0 + 5), [0, 1]),
        Lane(1, 0, 1, (E0 + 30, N0 + 15), (E0, N0 + 15), [2, 3], flipped=True, dump_point=(E0 - 5, N0 + 15), extended_m=1.5),
    ]
    p.base_poses = [
        BasePose(0, E0 + 5, N0 + 5, math.pi / 2, 0, 0, 0),  # facing grid north
        BasePose(1, E0 + 7.5, N0 + 5, math.pi, 0, 0, 0),  # facing west
        BasePose(2, E0 + 25, N0 + 15, 0.0, 0, 1, 1),  # facing east
        BasePose(3, E0 + 22.5, N0 + 15, -math.pi / 2, 0, 1, 1, "forward"),  # facing south
    ]
    p.metrics = PlanMetrics(S_p=1.5, coverage=0.99, extra={"nan_metric": float("nan")})
    p.warnings = ["hand-made"]
    p.config = PlannerConfig(preset="bulk")
    return p


def _strip(doc: dict) -> dict:
    doc = dict(doc)
    doc.pop("generator")
    return doc


def test_schema_is_a_valid_draft_2020_12_schema():
    jsonschema.Draft202012Validator.check_schema(plan_schema())
    assert plan_schema()["$schema"].endswith("2020-12/schema")


def test_plan_json_validates_and_round_trips(tmp_path: Path):
    plan = hand_plan()
    text = to_json(plan)
    doc = json.loads(text)
    validate(doc)
    assert doc["metrics"]["nan_metric"] is None  # NaN is not JSON
    assert doc["site"]["crs"]["epsg"] == 32632
    assert doc["site"]["grid"] == {"transform": [0.5, 0.0, E0 - 10, 0.0, -0.5, N0 + 30], "rows": 80, "cols": 100, "resolution_m": 0.5}
    assert [z["name"] for z in doc["base_poses"][0]["zones"]] == [z.name for z in plan.machine.zones]
    path = write_plan_json(plan, tmp_path / "plan" / "plan.json")
    back = from_json(path)
    assert len(back.base_poses) == 4 and back.lanes[1].flipped and back.lanes[1].dump_point == (E0 - 5, N0 + 15)
    assert back.areas[0].polygon.equals(plan.areas[0].polygon)
    assert back.machine == plan.machine
    assert _strip(json.loads(to_json(back))) == _strip(doc)


def test_pose_geodesy_on_the_central_meridian():
    plan = hand_plan()
    plan.base_poses[0].x = E0  # exactly on 9 deg E
    for p in plan.base_poses:
        p.height = 450.0
    doc = plan_to_dict(plan)
    poses = doc["base_poses"]
    assert poses[0]["lon_deg"] == pytest.approx(9.0, abs=1e-12)
    # Grid north is true north on the central meridian; elsewhere convergence < 0.01 deg 25 m off it.
    assert min(poses[0]["heading_true_deg"], 360 - poses[0]["heading_true_deg"]) < 1e-6
    assert poses[1]["heading_true_deg"] == pytest.approx(270.0, abs=0.01)
    assert poses[2]["heading_true_deg"] == pytest.approx(90.0, abs=0.01)
    assert poses[3]["heading_true_deg"] == pytest.approx(180.0, abs=0.01)
    for p in poses:
        lat, lon, h = ecef_to_lla(np.array([[p["ecef_x_m"], p["ecef_y_m"], p["ecef_z_m"]]]))
        assert h[0] == pytest.approx(450.0, abs=1e-6)
        assert lat[0] == pytest.approx(p["lat_deg"], abs=1e-10) and lon[0] == pytest.approx(p["lon_deg"], abs=1e-10)
    # ECEF y/x = tan(lon) on the sphere and the ellipsoid alike.
    assert poses[0]["ecef_y_m"] / poses[0]["ecef_x_m"] == pytest.approx(math.tan(math.radians(9.0)), rel=1e-12)


def test_heights_from_elevation_take_nearest_valid_cell():
    plan = hand_plan()
    rows, cols = plan.grid_shape
    z = np.full((rows, cols), 400.0) + np.arange(cols)[None, :] * 0.1  # 0.1 m per column
    t = plan.grid_transform
    # Pose 0 stands on a NaN hole; the hole is narrow in x, so the nearest valid cell is one column away.
    c0 = int((plan.base_poses[0].x - t.c) / t.a)
    r0 = int((plan.base_poses[0].y - t.f) / t.e)
    z[r0 - 3 : r0 + 4, c0 : c0 + 1] = np.nan
    sample_heights(plan, z, t)
    assert plan.base_poses[1].height == pytest.approx(400.0 + 0.1 * int((plan.base_poses[1].x - t.c) / t.a))
    assert plan.base_poses[0].height in (pytest.approx(400.0 + 0.1 * (c0 - 1)), pytest.approx(400.0 + 0.1 * (c0 + 1)))
    sample_heights(plan, np.full((rows, cols), np.nan), t)
    doc = plan_to_dict(plan)
    validate(doc)
    assert doc["base_poses"][0]["height_ellipsoidal_m"] is None and doc["base_poses"][0]["ecef_x_m"] is None


def test_invalid_plan_json_is_a_one_line_user_error(tmp_path: Path):
    doc = json.loads(to_json(hand_plan()))
    del doc["base_poses"][0]["yaw_rad"]
    bad = tmp_path / "plan.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(SitemapError) as exc:
        from_json(bad)
    msg = str(exc.value)
    assert "\n" not in msg and str(bad) in msg and "base_poses/0" in msg and "yaw_rad" in msg
    doc["schema_version"] = "2.0.0"
    bad.write_text(json.dumps(doc))
    with pytest.raises(SitemapError, match="version 2.0.0"):
        from_json(bad)
    bad.write_text("{not json")
    with pytest.raises(SitemapError, match="not valid JSON"):
        from_json(bad)


def test_geojson_features_parse_back_in_wgs84(tmp_path: Path):
    plan = hand_plan()
    path = write_plan_geojson(plan, tmp_path / "plan.geojson")
    fc = json.loads(path.read_text())
    kinds: dict[str, int] = {}
    for f in fc["features"]:
        kinds[f["properties"]["kind"]] = kinds.get(f["properties"]["kind"], 0) + 1
    assert kinds == {"area": 1, "cell": 2, "lane": 2, "dump_point": 1, "path": 1, "base_pose": 4, "zone": 4 * len(plan.machine.zones)}
    area = shape(next(f["geometry"] for f in fc["features"] if f["properties"]["kind"] == "area"))
    assert area.exterior.is_ccw  # RFC 7946 right-hand rule
    lon0, lat0, lon1, lat1 = area.bounds
    assert 8.99 < lon0 < lon1 < 9.01 and 47.3 < lat0 < lat1 < 47.4
    # 30 m east-west at 47.37 deg N is 30 / (111320 cos(lat)) deg of longitude (to 0.5 %).
    assert (lon1 - lon0) == pytest.approx(30 / (111320 * math.cos(math.radians(47.37))), rel=5e-3)
    pose = next(f for f in fc["features"] if f["properties"]["kind"] == "base_pose")
    assert pose["properties"]["x_m"] == E0 + 5 and pose["geometry"]["type"] == "Point"
    assert len(plan_to_geojson(plan, zones=False)["features"]) == 11


def test_kml_parses_back_with_arrows_lanes_and_cells(tmp_path: Path):
    plan = hand_plan()
    path = write_plan_kml(plan, tmp_path / "plan.kml")
    root = ElementTree.parse(path).getroot()
    folders = {f.findtext("k:name", namespaces=KML_NS): f for f in root.iter("{http://www.opengis.net/kml/2.2}Folder")}
    assert {"Dig areas", "Cells", "Lanes", "Base poses", "Pose path", "Workspace zones", "Dump points"} <= set(folders)

    def placemarks(name: str) -> list:
        return folders[name].findall(".//k:Placemark", KML_NS)

    assert len(placemarks("Dig areas")) == 1 and len(placemarks("Cells")) == 2 and len(placemarks("Lanes")) == 2
    assert len(placemarks("Base poses")) == 4 and len(placemarks("Workspace zones")) == 4 * len(plan.machine.zones)
    assert len(placemarks("Dump points")) == 1
    # Each pose arrow is turned to its geodetic heading (styles may be shared or inline).
    styles = {s.get("id"): s for s in root.iter("{http://www.opengis.net/kml/2.2}Style")}
    headings = []
    for pm in placemarks("Base poses"):
        url = pm.findtext("k:styleUrl", namespaces=KML_NS)
        st = styles[url.lstrip("#")] if url else pm.find("k:Style", KML_NS)
        headings.append(float(st.find(".//k:IconStyle/k:heading", KML_NS).text))
    assert headings[1] == pytest.approx(270.0, abs=0.05) and headings[2] == pytest.approx(90.0, abs=0.05)
    # Cells have distinct fill colours.
    fills = set()
    for pm in placemarks("Cells"):
        url = pm.findtext("k:styleUrl", namespaces=KML_NS)
        st = styles[url.lstrip("#")] if url else pm.find("k:Style", KML_NS)
        fills.add(st.find(".//k:PolyStyle/k:color", KML_NS).text)
    assert len(fills) == 2


def test_png_is_written(tmp_path: Path):
    from matplotlib.image import imread

    path = write_plan_png(hand_plan(), tmp_path / "plan.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 300
    # Not a blank canvas.
    assert np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 20


# -- `sitemap plan` end to end on a site.tif built here ------------------------------------------

PIT = (15.6, 11.5)  # the paper's pit (m), 1 m deep


def pit_site(path: Path, dump_east_m: float = 6.0, resolution: float = 0.1) -> Path:
    """site.tif: the paper's pit, a fence (no-go strip) along its north side, a permanent dump east of it."""
    from sitemap.grid import SiteGrid

    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (E0 - 25, N0 - 25, E0 + PIT[0] + dump_east_m + 8 + 10, N0 + 25), resolution)
    X, Y = g.cell_centers()
    pit = (X >= E0) & (X < E0 + PIT[0]) & (Y >= N0) & (Y < N0 + PIT[1])
    mask = np.zeros(g.shape, np.float32)
    mask[pit] = 1
    mask[(X >= E0 + PIT[0] + dump_east_m) & (X < E0 + PIT[0] + dump_east_m + 8) & (Y >= N0) & (Y < N0 + PIT[1])] = 2
    mask[(X >= E0 - 3) & (X < E0 + PIT[0] + 3) & (Y >= N0 + PIT[1] + 2.5) & (Y < N0 + PIT[1] + 2.9)] = 4
    elev = (450.0 + 0.01 * (X - E0)).astype(np.float32)  # 1 % slope to the east
    g["elevation"] = elev
    g["target_elevation"] = np.where(pit, elev - 1.0, elev).astype(np.float32)
    g["excavation_mask"] = mask
    g["occupancy"] = np.zeros(g.shape, np.float32)
    g["traversable"] = np.ones(g.shape, np.float32)
    return g.write(path / "site.tif")


def _run(args: list[str]):
    from typer.testing import CliRunner

    from pipelines.cli import app

    return CliRunner().invoke(app, args)


def test_sitemap_plan_writes_all_four_files_for_the_paper_pit(tmp_path: Path):
    from planning.workspace import footprint_polygon

    pit_site(tmp_path)
    res = _run(["plan", "--site", str(tmp_path), "--quiet", "--no-paths"])  # navigation: tests/test_navigation.py
    assert res.exit_code == 0, res.output
    out = tmp_path / "plan"
    assert sorted(p.name for p in out.iterdir()) == ["plan.geojson", "plan.json", "plan.kml", "plan.png"]
    doc = json.loads((out / "plan.json").read_text())
    validate(doc)  # a real planner run follows the schema
    assert doc["site"]["grid"]["resolution_m"] == pytest.approx(0.1) and doc["site"]["crs"]["epsg"] == 32632
    pit = box(E0, N0, E0 + PIT[0], N0 + PIT[1])
    fence = box(E0 - 3, N0 + PIT[1] + 2.5, E0 + PIT[0] + 3, N0 + PIT[1] + 2.9)
    (area,) = doc["areas"]
    assert shape(area["polygon"]).symmetric_difference(pit).area < 0.05 * pit.area
    # Feasible start corners are corners of the pit (at most its four).
    corners = [(E0, N0), (E0 + PIT[0], N0), (E0 + PIT[0], N0 + PIT[1]), (E0, N0 + PIT[1])]
    assert 1 <= len(area["feasible_start_corners_xy_m"]) <= 4
    for c in area["feasible_start_corners_xy_m"]:
        assert min(math.dist(c, k) for k in corners) < 0.5
    plan = from_json(out / "plan.json")
    for p in plan.base_poses:
        assert not footprint_polygon(plan.machine, p.x, p.y, p.yaw, margin=True).intersects(fence)
        # Ground height = the site's elevation band at the pose (1 % slope), ECEF consistent.
        assert p.height == pytest.approx(450.0 + 0.01 * (p.x - E0), abs=0.01)
    for pd in doc["base_poses"]:
        lat, lon, h = ecef_to_lla(np.array([[pd["ecef_x_m"], pd["ecef_y_m"], pd["ecef_z_m"]]]))
        assert h[0] == pytest.approx(pd["height_ellipsoidal_m"], abs=1e-6)
    # The dump point of each lane that has one lies in the permanent dump area (or at its edge).
    dump = box(E0 + PIT[0] + 6, N0, E0 + PIT[0] + 14, N0 + PIT[1])
    for ln in plan.lanes:
        if ln.dump_point is not None:
            assert dump.buffer(0.5).contains(shapely_point(ln.dump_point))
    assert doc["metrics"]["S_w"] > 0 and doc["metrics"]["coverage"] >= 0.99
    fc = json.loads((out / "plan.geojson").read_text())
    assert sum(f["properties"]["kind"] == "base_pose" for f in fc["features"]) == len(plan.base_poses)
    root = ElementTree.parse(out / "plan.kml").getroot()
    assert len(list(root.iter("{http://www.opengis.net/kml/2.2}Placemark"))) > len(plan.base_poses)
    assert (out / "plan.png").read_bytes()[:4] == b"\x89PNG"


def shapely_point(xy):
    from shapely.geometry import Point

    return Point(xy)


def test_sitemap_plan_infeasible_dumping_exits_nonzero_with_one_line(tmp_path: Path):
    pit_site(tmp_path, dump_east_m=60.0, resolution=0.2)  # the dump is beyond any lane extension
    res = _run(["plan", "--site", str(tmp_path), "--quiet"])
    assert res.exit_code != 0
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert "area 0" in lines[0] and "lane" in lines[0] and "dumping" in lines[0] and "site.tif" in lines[0]
    assert not (tmp_path / "plan").exists()  # no partial output


def test_sitemap_plan_without_site_tif_says_which_stage_makes_it(tmp_path: Path):
    res = _run(["plan", "--site", str(tmp_path), "--quiet"])
    assert res.exit_code != 0 and "sitemap layers" in res.stderr
