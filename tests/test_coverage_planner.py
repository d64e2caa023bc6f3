"""The global coverage planner end to end: lanes, collisions, dig order, coverage, dumping, the paper's pit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import CRS
from shapely.geometry import Point, Polygon, box
from shapely.ops import unary_union

from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.planner import plan_areas, plan_site
from planning.workspace import dig_zone_polygon, footprint_polygon, lane_spacing, pose_spacing
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile

M = MachineProfile()
S_LANE = lane_spacing(M)
S_POSE = pose_spacing(M)
UTM = CRS.from_epsg(32632)
X0, Y0 = 465_000.0, 5_247_000.0  # somewhere in Zürich, UTM 32N: absolute coordinates on purpose

C_OBSTACLE = Polygon([(10, 4), (20, 4), (20, 7), (13, 7), (13, 13), (20, 13), (20, 16), (10, 16)])


def _at(g, dx=X0, dy=Y0):
    from shapely import affinity

    return affinity.translate(g, dx, dy)


def strict_coverage(plan, area) -> float:
    """Share of the area inside some pose's dig zones (front, front sides), by polygon union."""
    dug = unary_union([dig_zone_polygon(M, p.x, p.y, p.yaw, resolution=64) for p in plan.base_poses])
    return dug.buffer(1e-6).intersection(area).area / area.area


def assert_footprints_clear(plan, blocked):
    for p in plan.base_poses:
        fp = footprint_polygon(M, p.x, p.y, p.yaw, margin=True)
        assert not fp.intersects(blocked), f"pose {p.index} touches an obstacle"


def assert_never_on_dug_cells(plan):
    """Simulate the dig order: when a pose is used, the cells visited before its own are dug."""
    cells = {c.id: c for c in plan.cells}
    area_order = [a.id for a in plan.areas]
    for p in plan.base_poses:
        own = cells[p.cell_id]
        earlier = [
            c.polygon
            for c in plan.cells
            if (area_order.index(c.area_id) < area_order.index(own.area_id)) or (c.area_id == own.area_id and c.visit_order < own.visit_order)
        ]
        if not earlier:
            continue
        fp = footprint_polygon(M, p.x, p.y, p.yaw, margin=True)
        assert fp.intersection(unary_union(earlier)).area < 1e-4, f"pose {p.index} stands on dug ground"


def test_rectangle_one_cell_straight_zigzag():
    area = _at(box(0, 0, 4 * S_LANE, 2 * S_LANE))  # a whole number of lanes either way
    cfg = PlannerConfig(optimize_orientation=False, subroutines=["along"], flip_last_lane=False)
    plan = plan_areas(area, M, cfg, crs=UTM)
    assert len(plan.areas) == 1 and len(plan.cells) == 1
    a = plan.areas[0]
    assert a.theta == pytest.approx(0.0, abs=1e-9) or a.theta == pytest.approx(math.pi, abs=1e-9)
    lanes = plan.lanes
    assert len(lanes) == 2
    dirs = []
    for ln in lanes:
        d = np.subtract(ln.end, ln.start)
        assert abs(d[1]) < 1e-6  # along x, parallel to the main axis
        dirs.append(np.sign(d[0]))
        poses = [plan.base_poses[i] for i in ln.pose_ids]
        xs = np.array([p.x for p in poses])
        assert np.allclose(np.abs(np.diff(xs)), S_POSE)  # poses at pose_spacing
        assert all(abs(p.y - poses[0].y) < 1e-6 for p in poses)
        # the machine faces against the driving direction (digs, then backs up)
        assert all(math.cos(p.yaw) * np.sign(d[0]) < -0.999 for p in poses)
    assert dirs[0] == -dirs[1]  # zig-zag
    ys = sorted(ln.start[1] for ln in lanes)
    assert np.diff(ys) == pytest.approx([S_LANE])  # evenly spaced at lane_spacing
    assert ys[0] - Y0 == pytest.approx(S_LANE / 2)  # each lane owns a band of one spacing
    assert strict_coverage(plan, area) >= 0.999
    assert plan.metrics.coverage_strict >= 0.999


def test_default_config_rectangle_is_evenly_spaced_parallel_lanes():
    area = _at(box(0, 0, 3 * S_LANE, 20.0))
    plan = plan_areas(area, M, PlannerConfig(), crs=UTM)
    assert len(plan.cells) == 1
    vecs = [np.subtract(ln.end, ln.start) for ln in plan.lanes]
    unit = [v / np.linalg.norm(v) for v in vecs]
    assert all(abs(abs(float(np.dot(unit[0], u))) - 1) < 1e-9 for u in unit)  # parallel
    normal = np.array([-unit[0][1], unit[0][0]])
    offs = sorted(float(np.dot(normal, ln.start)) for ln in plan.lanes)
    gaps = np.diff(offs)
    assert np.allclose(gaps, gaps[0]) and gaps[0] <= S_LANE + 1e-9
    assert strict_coverage(plan, area) >= 0.99


def test_footprints_clear_of_obstacles():
    area = _at(box(0, 0, 45, 32))
    inner = _at(box(18, 12, 26, 19))  # an obstacle inside the dig area
    fence = _at(box(-6, 34.0, 52, 34.3))  # a fence just beyond the north edge
    tree = _at(Point(47.5, 10).buffer(1.0))  # a tree off the east edge
    obstacles = unary_union([inner, fence, tree])
    plan = plan_areas(area, M, PlannerConfig(), obstacles=obstacles, crs=UTM)
    assert plan.base_poses
    assert_footprints_clear(plan, obstacles)
    assert_never_on_dug_cells(plan)
    assert plan.metrics.coverage >= 0.99


def test_no_pose_on_dug_cells_around_a_concave_obstacle():
    area = _at(box(0, 0, 30, 20).difference(C_OBSTACLE))
    plan = plan_areas(area, M, PlannerConfig(), obstacles=_at(C_OBSTACLE), crs=UTM)
    assert len(plan.cells) >= 3
    assert_footprints_clear(plan, _at(C_OBSTACLE))
    assert_never_on_dug_cells(plan)
    # every cell is visited exactly once, in post-order positions 0..n-1
    assert sorted(c.visit_order for c in plan.cells) == list(range(len(plan.cells)))


@pytest.mark.parametrize(
    "shape",
    [
        box(0, 0, 38, 23),
        Polygon([(0, 0), (42, 0), (42, 14), (16, 14), (16, 36), (0, 36)]),  # L-shape
        box(0, 0, 44, 30).difference(box(16, 11, 27, 19)),  # rectangle with a hole
    ],
    ids=["rectangle", "L", "hole"],
)
def test_strict_coverage_of_simple_shapes(shape):
    area = _at(shape)
    holes = unary_union([Polygon(r) for r in area.interiors]) if area.interiors else None
    plan = plan_areas(area, M, PlannerConfig(), obstacles=holes, crs=UTM)
    assert strict_coverage(plan, area) >= 0.99
    assert plan.metrics.coverage_strict >= 0.99
    if holes is not None:
        assert_footprints_clear(plan, holes)
    assert_never_on_dug_cells(plan)


def test_dumping_out_of_reach_is_infeasible_with_its_reason():
    pit = _at(box(0, 0, 15.6, 11.5))
    far_dump = _at(box(60, 0, 70, 10))
    with pytest.raises(PlanningInfeasible) as err:  # one θ is enough (CI time): no lane reaches
        plan_areas(pit, M, PlannerConfig(optimize_orientation=False), dump=far_dump, crs=UTM)
    e = err.value
    assert e.constraint == "dumping" and e.area_id == 0 and e.lane_id is not None
    assert "dump" in str(e) and "lane" in str(e)


def test_lane_extended_to_reach_a_dump():
    pit = _at(box(0, 0, 15.6, 11.5))
    dump = _at(box(31, -3, 37, 14.5))  # beyond the dump zones' reach of the last pose
    cfg = PlannerConfig(optimize_orientation=False)
    plan = plan_areas(pit, M, cfg, dump=dump, crs=UTM)
    ext = [ln for ln in plan.lanes if ln.extended_m > 0]
    assert ext, "the lane had to be extended"
    for ln in plan.lanes:
        assert ln.dump_point is not None
        assert dump.buffer(1e-6).contains(Point(ln.dump_point))
    for ln in ext:
        last = plan.base_poses[ln.pose_ids[-1]]
        assert math.dist(ln.end, (last.x, last.y)) == pytest.approx(ln.extended_m)
        assert not footprint_polygon(M, ln.end[0], ln.end[1], last.yaw).intersects(dump)
    with pytest.raises(PlanningInfeasible):
        plan_areas(pit, M, PlannerConfig(optimize_orientation=False, max_lane_extension_m=0.0), dump=dump, crs=UTM)


def test_lane_ends_at_the_dump_its_soil_flows_to():
    """§III-B6: the lane's soil reaches the permanent dump before the machine leaves the
    lane, so the lane's LAST stand reaches it. The machine digs ahead and retreats (its
    soil flows behind it): the lane is driven towards the dump, facing away from it."""
    from planning.workspace import zone_polygon

    pit = _at(box(0, 0, 15.6, 11.5))
    dump = _at(box(19.0, 0, 29.0, 11.5))  # the sample's "Deponie Ost": 3.4 m beyond the east end
    cfg = PlannerConfig(optimize_orientation=False)
    plan = plan_areas(pit, M, cfg, dump=dump, crs=UTM)
    dump_zones = [z for z in M.zones if z.dump]
    for ln in plan.lanes:
        poses = [plan.base_poses[i] for i in ln.pose_ids]
        last = poses[-1]
        assert any(zone_polygon(z, last.x, last.y, last.yaw).intersects(dump) for z in dump_zones), ln.id
        if len(poses) > 1:  # driven east (towards the dump), facing west
            assert poses[-1].x > poses[0].x and math.cos(last.yaw) < -0.9, ln.id
    # the lane-soil check: the soil is the pit's cut the lane's patches hold (depth 1 m), the
    # room the dump zones' sector area (analytic) where the dump covers them all
    from planning.coverage.soil_room import lane_soil, soil_room_warnings

    everywhere = box(X0 - 100, Y0 - 100, X0 + 100, Y0 + 100)
    sectors = sum(0.5 * (z.r_max**2 - z.r_min**2) * (z.angle_max - z.angle_min) for z in dump_zones)
    soil = lane_soil(plan, everywhere, 1.0, 1.5)
    assert soil and all(s.room_m3 == pytest.approx(1.5 * sectors, rel=0.01) for s in soil)
    total = sum(s.soil_m3 for s in soil)
    assert 0.8 * pit.area <= total <= pit.area * 1.0001  # patches are disjoint parts of the pit
    # the real dump, 3.4 m off: part of the zones only, far less than the pit's 179 m3
    warn = soil_room_warnings(plan, dump, 1.0, 1.5)
    assert warn and all(s.room_m3 < 1.5 * sectors / 2 for s in lane_soil(plan, dump, 1.0, 1.5))
    # the old rule (any stand, a zone touching the dump): the first stand at the dump end, whose
    # front-side zones graze the dump, is enough, and the lane carries its soil away from it
    old_rule = PlannerConfig(optimize_orientation=False, dump_last_stands=0, dump_min_area_m2=0.0)
    old = plan_areas(pit, M, old_rule, dump=dump, crs=UTM)
    assert any(old.base_poses[ln.pose_ids[0]].x > old.base_poses[ln.pose_ids[-1]].x for ln in old.lanes if len(ln.pose_ids) > 1)


def test_soil_weight_ends_the_lane_at_the_dump_with_room():
    """c_soil (eq. 3 plus the lane's soil beyond its last stand's dump room): of two dumps
    the last stand can reach, the lane ends at the one that holds more of its soil."""
    pit = _at(box(0, 0, 15.6, 5))  # one lane, 78 m3 at 1 m
    small = _at(box(21.0, 1.0, 23.0, 4.0))  # 6 m2 east
    large = _at(box(-16.0, -6.0, -6.0, 11.0))  # 170 m2 west
    dumps = unary_union([small, large])
    plan = plan_areas(pit, M, PlannerConfig(c_soil=5.0), dump=dumps, crs=UTM, cut_depth_m=1.0)
    (ln,) = [ln for ln in plan.lanes if len(ln.pose_ids) > 1]
    first, last = plan.base_poses[ln.pose_ids[0]], plan.base_poses[ln.pose_ids[-1]]
    assert last.x < first.x  # driven west, towards the large dump
    assert large.buffer(0.01).contains(Point(ln.dump_point))
    # the overflow is eq. 3's term: the lane's soil less the room (1.5 m over the dump in reach)
    assert plan.areas[0].cost["soil_overflow_m3"] < 0.6 * pit.area


def test_two_areas_are_ordered_and_do_not_stand_on_each_other():
    a = _at(box(0, 0, 30, 14))
    b = _at(box(0, 14.5, 30, 17))  # a strip 0.5 m off: a lane along it would stand on the other area
    plan = plan_areas(unary_union([a, b]), M, PlannerConfig(), crs=UTM)
    assert len(plan.areas) == 2
    assert_never_on_dug_cells(plan)
    assert strict_coverage(plan, unary_union([a, b])) >= 0.99
    assert [p.index for p in plan.base_poses] == list(range(len(plan.base_poses)))


# -- the paper's pit (§V-B): 15.6 m × 11.5 m × 1 m, a fence on one side, a permanent dump beside it


def _pit_site(tmp_path):
    res = 0.1
    grid = SiteGrid.from_bounds(UTM, (X0 - 20, Y0 - 15, X0 + 40, Y0 + 25), res)
    X, Y = grid.cell_centers()
    lx, ly = X - X0, Y - Y0
    mask = np.zeros(grid.shape, dtype=np.float32)
    pit = (lx >= 0) & (lx <= 15.6) & (ly >= 0) & (ly <= 11.5)
    mask[pit] = 1
    mask[(lx >= 26) & (lx <= 34) & (ly >= -4) & (ly <= 15)] = 2  # permanent dump, east of the pit
    fence = (ly >= 13.2) & (ly <= 13.5) & (lx >= -15) & (lx <= 35)
    mask[fence] = 4  # no-go: the fence along the north side
    elevation = np.full(grid.shape, 410.0, dtype=np.float32)
    target = np.where(pit, 409.0, elevation).astype(np.float32)
    grid["elevation"] = elevation
    grid["target_elevation"] = target
    grid["excavation_mask"] = mask
    grid["occupancy"] = np.zeros(grid.shape, dtype=np.float32)
    path = grid.write(tmp_path / "site.tif")
    return SiteGrid.read(path)


def test_paper_pit_plans_from_site_tif_and_keeps_only_feasible_corners(tmp_path):
    site = _pit_site(tmp_path)
    plan = plan_site(site, M, PlannerConfig())
    assert len(plan.areas) == 1
    a = plan.areas[0]
    assert a.polygon.area == pytest.approx(15.6 * 11.5, rel=0.01)
    assert plan.crs == UTM and plan.grid_shape == site.shape
    # every lane reaches the dump east of the pit: it must end in the east, so only the
    # two western corners can start the plan; the eastern ones are infeasible
    corners = a.feasible_start_corners
    assert 1 <= len(corners) <= 2
    assert all(x - X0 < 1.0 for x, _ in corners), corners
    assert a.start_corner in corners
    dump = box(X0 + 26, Y0 - 4, X0 + 34, Y0 + 15)
    fence = box(X0 - 15, Y0 + 13.2, X0 + 35, Y0 + 13.5)
    for ln in plan.lanes:
        assert ln.dump_point is not None and dump.buffer(0.2).contains(Point(ln.dump_point))
    assert_footprints_clear(plan, fence.buffer(0.05))
    for p in plan.base_poses:  # never on the spoil heap either
        assert not footprint_polygon(M, p.x, p.y, p.yaw).intersects(dump.buffer(-0.1))
        assert p.height == pytest.approx(410.0)
    assert strict_coverage(plan, box(X0, Y0, X0 + 15.6, Y0 + 11.5)) >= 0.99


def test_paper_pit_with_dump_on_the_fence_side_flips_the_corners(tmp_path):
    pit = _at(box(0, 0, 15.6, 11.5))
    fence = _at(box(-15, 13.2, 35, 13.5))
    west_dump = _at(box(-18, -4, -10, 12))
    plan = plan_areas(pit, M, PlannerConfig(), obstacles=fence, dump=west_dump, crs=UTM)
    corners = plan.areas[0].feasible_start_corners
    assert corners and all(x - X0 > 14.6 for x, _ in corners)


def test_trench_preset_follows_the_trench_axis():
    from shapely import affinity

    axis = math.radians(30)
    trench = _at(affinity.rotate(box(0, 0, 60, 4), 30, origin=(0, 0)))
    plan = plan_areas(trench, M, PlannerConfig(preset="trench"), crs=UTM)
    d = abs(plan.areas[0].theta - axis) % math.pi
    assert min(d, math.pi - d) < math.radians(2)
    assert plan.areas[0].main_axis == pytest.approx(axis, abs=1e-4)  # outlines are snapped to 1 mm
    assert strict_coverage(plan, trench) >= 0.99


def test_dig_order_check_knows_who_digs_last():
    from planning.dig_order.grid import DigOrderCheck

    area = box(0, 0, 30, 10)
    check = DigOrderCheck(M, area, sample=0.25)
    digger = (5.0, 5.0, 0.0)  # faces +x: its front zone digs x in [9.5, 12]
    stander = (11.0, 5.0, 0.0)  # stands on that ground
    bad = check.violations(np.array([digger, stander]))
    assert bad.tolist() == [False, True]
    # reversed, the stander leaves first and the digger digs afterwards: fine
    assert not check.violations(np.array([stander, digger])).any()
    # the same ground reachable again after the stander left: it can be dug then
    assert not check.violations(np.array([digger, stander, digger])).any()


# -- GEOS robustness: real footprints that once raised TopologyException in the planner

TOPOLOGY_CASES = ["way/108633056", "way/112795856", "way/13952883", "way/369250594"]


@pytest.mark.slow
def test_footprints_that_tripped_geos_plan_at_every_orientation():
    from pathlib import Path

    from shapely import affinity

    from planning.bench.datasets import building_site, read_footprints
    from planning.coverage.areas import dig_areas
    from planning.coverage.collision import Blocker
    from planning.coverage.theta_plan import AreaContext, evaluate_theta

    path = Path(__file__).resolve().parents[1] / "data" / "benchmarks" / "zurich_foundations_dev.geojson"
    fp = read_footprints(path)
    cfg = PlannerConfig()
    for fid in TOPOLOGY_CASES:
        site = building_site("foundations", fid, fp.polygons[fp.ids.index(fid)])
        plan = plan_areas(site.dig, M, cfg, obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
        assert plan.metrics.coverage_strict >= 0.99, fid
        assert plan.metrics.n_on_dug_ground == 0, fid
        # every orientation on a 4° grid decomposes and evaluates without a GEOS error
        b = site.dig.bounds
        local = affinity.translate(site.dig, -round((b[0] + b[2]) / 2), -round((b[1] + b[3]) / 2))
        for k, area in enumerate(dig_areas(local)):
            ctx = AreaContext(k, area, M, cfg, Blocker(None), None)
            for theta in np.radians(np.arange(0.0, 180.0, 4.0)):
                evaluate_theta(ctx, float(theta))
