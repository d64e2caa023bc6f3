"""No base pose on dug ground: the incremental exact test, closing stands, and the benchmark sites that failed.

Ground is dug by the *last* pose whose dig zones reach it (the local planner's only
safe reading); a pose stands on dug ground when its footprint covers ground that an
earlier pose reaches and no later one does. The brute-force reference below applies
that definition directly on a grid, independently of ``DigOrderCheck``'s caches.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from planning.config import PlannerConfig
from planning.coverage.collision import Blocker
from planning.coverage.planner import plan_areas
from planning.dig_order.grid import DigOrderCheck
from planning.workspace import footprint_polygon, points_in_dig_zones
from sitemap.machine import MachineProfile

M = MachineProfile()
DATA = Path(__file__).resolve().parents[1] / "data" / "benchmarks"


def on_dug_reference(area, poses: np.ndarray, sample: float = 0.25, shrink: float = 0.1) -> np.ndarray:
    """The definition, by brute force: per pose, does its footprint cover ground whose last reacher is earlier?"""
    x0, y0, x1, y1 = area.bounds
    gx, gy = np.meshgrid(np.arange(x0 + sample / 2, x1, sample), np.arange(y0 + sample / 2, y1, sample))
    inside = shapely.contains_xy(area, gx, gy)
    px, py = gx[inside], gy[inside]
    last = np.full(len(px), -1)
    for i, (x, y, yaw) in enumerate(poses):
        last[points_in_dig_zones(M, x, y, yaw, px, py)] = i
    hl, hw = M.footprint.length / 2 - shrink, M.footprint.width / 2 - shrink
    bad = np.zeros(len(poses), dtype=bool)
    for i, (x, y, yaw) in enumerate(poses):
        u = (px - x) * math.cos(yaw) + (py - y) * math.sin(yaw)
        v = -(px - x) * math.sin(yaw) + (py - y) * math.cos(yaw)
        under = (np.abs(u) <= hl) & (np.abs(v) <= hw)
        bad[i] = bool((under & (last >= 0) & (last < i)).any())
    return bad


def test_appended_candidates_are_judged_as_the_whole_sequence():
    """The repair appends candidate patterns to a fixed prefix without re-sweeping it:
    its verdict on the appended poses must equal the definition on the whole sequence."""
    area = box(0, 0, 24, 16)
    rng = np.random.default_rng(7)
    check = DigOrderCheck(M, area, sample=0.25)
    n_bad_seen = 0
    for trial in range(6):
        poses = np.column_stack([rng.uniform(0, 24, 14), rng.uniform(0, 16, 14), rng.uniform(-math.pi, math.pi, 14)])
        truth = on_dug_reference(area, poses)
        assert check.violations(poses).tolist() == truth.tolist()
        for n0 in (0, 5, 9, 13):
            got = check.appended_violations(check.reach(poses[:n0]), poses[n0:])
            assert got.tolist() == truth[n0:].tolist(), (trial, n0)
        n_bad_seen += int(truth.sum())
    assert n_bad_seen > 5  # the random sequences do exercise the violation case


def test_closing_stand_digs_the_ground_under_a_lane_end_after_it():
    """A stand on ground an earlier stand reached (a lane end against a wall) gets a
    closing stand after it, on free ground, so that ground is dug once it has left."""
    from planning.coverage.closing import add_closing_stands, closing_pattern
    from planning.coverage.theta_plan import AreaContext

    area = box(0, 3, 30, 9)  # a 6 m street
    wall = box(18, -5, 24, 17)  # beyond the lane end: no stand there
    ctx = AreaContext(0, area.difference(wall), M, PlannerConfig(), Blocker(wall), None)
    digger = closing_pattern(0, 5.0, 6.0, 0.0, ctx.weights)  # faces +x: digs x in [9.5, 12]
    lane_end = closing_pattern(1, 13.5, 6.0, math.pi, ctx.weights)  # stands partly on that ground, backed against the wall
    before = on_dug_reference(ctx.polygon, np.array([[5.0, 6.0, 0.0], [13.5, 6.0, math.pi]]))
    assert before.tolist() == [False, True]
    pats, n_bad, extra = add_closing_stands(ctx, [digger, lane_end])
    assert n_bad == 0 and len(pats) >= 3 and extra > 0
    assert pats[0] is digger and pats[1] is lane_end  # closing stands come after the lane end
    from planning.coverage.corner_dp import pattern_poses

    poses, _ = pattern_poses(pats)
    assert not on_dug_reference(ctx.polygon, poses).any()
    for x, y, yaw in poses[2:]:
        assert not footprint_polygon(M, x, y, yaw, margin=True).intersects(wall)


def _bench_check(site, plan) -> None:
    from planning.bench.metrics import evaluate

    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    m = evaluate(site, poses, M)
    assert m.success, m.reasons
    assert m.n_collisions == 0 and m.n_off_map == 0 and m.n_on_dug == 0
    return m


def test_exterior_strip_along_a_wall_is_covered():
    """Exterior Foundations relation/4235320: a 4 m strip between the building and the
    dig box; standing in it hits the wall, the full sideways shift leaves the map.
    The half shift stands beside it (coverage was 0.83)."""
    from planning.bench.datasets import building_site, read_footprints

    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    fid = "relation/4235320"
    site = building_site("exterior", fid, fp.polygons[fp.ids.index(fid)])
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    m = _bench_check(site, plan)
    assert m.coverage >= 0.99
    assert m.coverage_strict >= 0.9


@pytest.mark.slow
def test_exterior_crops_window_63_never_stands_on_dug_ground():
    """Exterior Crops window 63 (one 8200 m² street network between buildings): lane ends
    against walls stood on ground a neighbouring strip had reached (20 stands); the
    forward repair and closing stands clear them all."""
    site = _crop_site("exterior-crops", "63")
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    assert plan.metrics.n_on_dug_ground == 0
    m = _bench_check(site, plan)
    assert m.coverage >= 0.985


def test_coverage_stand_digs_the_patch_a_lane_end_leaves_against_a_wall():
    """Exterior Foundations way/89902507: a lane ending against the building leaves a
    patch under its last stand that no dig zone reaches (strict coverage 0.95); a
    coverage stand digs it, clear of dug ground and obstacles."""
    from planning.bench.datasets import building_site, read_footprints

    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    fid = "way/89902507"
    site = building_site("exterior", fid, fp.polygons[fp.ids.index(fid)])
    common = dict(obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    without = _bench_check(site, plan_areas(site.dig, M, PlannerConfig(coverage_stands=False, gap_stands=False), **common))
    plan = plan_areas(site.dig, M, PlannerConfig(), **common)
    with_stands = _bench_check(site, plan)
    assert with_stands.coverage_strict >= 0.98 > without.coverage_strict
    assert with_stands.n_poses <= without.n_poses + 3


@pytest.mark.parametrize("fid", ["way/282120489", "way/96879624"])
def test_slivers_between_the_check_grid_and_the_boundary_are_not_stood_on(fid):
    """Exterior Foundations: ground dug before a stand in a sliver between the
    planner's 0.25 m check grid and the dig area's boundary (0.12 m inside it) was
    seen by the benchmark's 0.2 m grid only; points along the boundary close the gap."""
    from planning.bench.datasets import building_site, read_footprints

    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    site = building_site("exterior", fid, fp.polygons[fp.ids.index(fid)])
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    _bench_check(site, plan)
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    for sample in (0.2, 0.1):  # finer grids than the planner's, independent of it
        assert not on_dug_reference(site.dig, poses, sample=sample, shrink=0.2).any()


def _crop_site(dataset: str, window: str):
    """One crop window of the benchmark's ``crops`` / ``exterior-crops`` datasets."""
    from planning.bench.datasets import build_sites, read_footprints

    fp = read_footprints(DATA / "zurich_buildings_all.geojson")
    win = read_footprints(DATA / "zurich_crops_dev.geojson")
    k = win.ids.index(window)
    win.ids, win.polygons = [win.ids[k]], [win.polygons[k]]
    (site,) = build_sites(dataset, fp, win)
    return site


def _exterior_crop(window: str):
    return _crop_site("exterior-crops", window)


def _cut(site, region):
    """``site`` with its dig ground cut to ``region`` (obstacles and map unchanged): the
    part of a crop window that reproduces a failure, at a fraction of the window's cost."""
    from planning.bench.datasets import BenchSite

    return BenchSite(
        id=f"{site.id}-cut", dataset=site.dataset, crs=site.crs, dig=site.dig.intersection(region), obstacles=site.obstacles, map_extent=site.map_extent
    )


@pytest.mark.slow
def test_street_network_of_narrow_strips_never_stands_on_dug_ground():
    """Exterior Crops window 46, its street network's eastern 160 m (11 800 m², 100+
    cells): at the best θ the sweep cuts the streets into strips narrower than a lane,
    so neighbouring strips' lanes run 4-8 m apart and the later strip's lane ends stand
    on ground the earlier strip reached; no other pattern or order clears them all
    (14 stands on dug ground, 66 in the whole window). The forward repair now keeps the
    best pattern with closing stands after it, or leaves a strip whose every stand would
    be on such ground to its neighbours."""
    from shapely.geometry import box

    from planning.bench.datasets import BenchSite

    full = _exterior_crop("46")
    cut = box(465660, 5246420, 465820, 5246580)
    site = BenchSite(id="46-east", dataset=full.dataset, crs=full.crs, dig=full.dig.intersection(cut), obstacles=full.obstacles, map_extent=full.map_extent)
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    assert plan.metrics.n_on_dug_ground == 0
    m = _bench_check(site, plan)  # the benchmark's own raster: no collision, on the map, never on dug ground
    assert m.coverage >= 0.96, m.coverage  # 0.898 before (the fallback plan with closing stands only at the end)
    assert m.coverage_strict >= 0.8, m.coverage_strict  # 0.791 before


@pytest.mark.parametrize("fid", ["way/791081533", "way/106669463", "way/37024471"])
def test_slivers_at_a_dig_zone_edge_are_not_stood_on(fid):
    """Exterior Foundations: ground 0-3 cm inside an earlier stand's dig zone and a few
    cm outside every later one's - a sliver the planner's 0.25 m grid stepped over -
    stood under a lane end (1-2 stands each on the benchmark's 0.2 m raster). Earlier
    stands' zones now count 0.1 m grown; an inserted coverage stand is checked against
    the whole sequence (way/37024471: its grown reach came before a stand on it)."""
    from planning.bench.datasets import building_site, read_footprints

    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    site = building_site("exterior", fid, fp.polygons[fp.ids.index(fid)])
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    assert plan.metrics.n_on_dug_ground == 0
    m = _bench_check(site, plan)
    assert m.coverage >= 0.99 and m.coverage_strict >= 0.9
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    assert not on_dug_reference(site.dig, poses, sample=0.2, shrink=0.2).any()  # a grid independent of the planner's


@pytest.mark.slow
def test_buildings_close_together_see_what_the_earlier_ones_dug():
    """Crops window 46 (30 buildings): a lane between two buildings stood on ground a
    neighbouring building's stands had reached (5 stands); making that ground no-stand
    ground left the lane nowhere to go. Each area's exact test now starts from the
    reach of the areas before it and the area is re-planned knowing it."""
    site = _crop_site("crops", "46")
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    m = _bench_check(site, plan)
    assert m.coverage >= 0.99 and m.coverage_strict >= 0.99


@pytest.mark.slow
def test_a_strip_is_visited_before_the_one_reaching_under_its_lane_ends():
    """Exterior Crops window 95 with θ = φ (one orientation, few alternatives): lane
    ends of a 26-stand lane stood on ground the parallel strip visited before had
    reached, and no closing stand had free ground to stand on (25 stands on dug
    ground). The closing repair visits that strip's cell first."""
    site = _exterior_crop("95")
    plan = plan_areas(site.dig, M, PlannerConfig(optimize_orientation=False), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    assert plan.metrics.n_on_dug_ground == 0
    m = _bench_check(site, plan)
    assert m.coverage >= 0.9, m.coverage  # 0.91 measured; the θ = φ ablation leaves some streets to neighbours


@pytest.mark.slow
def test_a_cell_no_lane_fits_without_dug_ground_is_left_to_its_neighbours():
    """Exterior Crops window 73 with θ = φ, its north-east quarter (7700 m²; the whole
    window costs ten times more): one cell's lanes all either collide or stand on cells
    dug before it, so the only orientation was infeasible and the site failed. In the
    lenient retry the cell is left to its neighbours and the gap stands."""
    site = _cut(_exterior_crop("73"), box(464285, 5246355, 464394, 5246463))  # smaller cuts plan even without the fix
    plan = plan_areas(site.dig, M, PlannerConfig(optimize_orientation=False), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    assert plan.metrics.n_on_dug_ground == 0
    assert any("left to their neighbours' stands and the gap stands" in w for w in plan.warnings)
    m = _bench_check(site, plan)
    assert m.coverage >= 0.98, m.coverage  # 0.997 measured on the cut (0.992 on the whole window)


@pytest.mark.slow
# Window 86 with pairs is left out (the CI budget): 72 tests the pairs where dropping fails, 86 the drop.
@pytest.mark.parametrize(("window", "repair"), [("86", "drop"), ("72", "chain")])
def test_lane_end_among_other_areas_reach_is_not_stood_on(window, repair, monkeypatch):
    """Crops window 86 (19 buildings): the last lane of a zig-zag between parking strips
    ended on ground the previous lane and another area's stands had reached (3 stands,
    4-13 m² under each); every closing stand round it stood on dug ground too and no
    move cleared it. The audit now inserts a pair: a stand digging the residue from
    dug ground, and one after it digging that. Without pairs (the last resort) it drops
    those lane-end stands, testing that no other stand comes onto dug ground, and
    gap stands take over what only they dug. Window 72 (29 buildings): a lane's last
    two stands on a small dig patch three earlier lanes reach (2.7 and 7.1 m²), where
    dropping them exposes more stands than it clears; the pair clears them."""
    import functools

    import planning.coverage.final_audit as final_audit
    from planning.coverage.dug_ground import closing_stand

    if repair == "drop":
        monkeypatch.setattr(final_audit, "closing_stand", functools.partial(closing_stand, chain=0))
    site = _crop_site("crops", window)
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    assert plan.metrics.n_on_dug_ground == 0
    m = _bench_check(site, plan)
    if repair == "drop":
        assert plan.metrics.n_dropped_stands >= 1 and any("dropped" in w for w in plan.warnings)
        assert m.coverage >= 0.995 and m.coverage_strict >= 0.99, (m.coverage, m.coverage_strict)
    else:
        assert plan.metrics.n_dropped_stands == 0
        assert m.coverage >= 0.999 and m.coverage_strict >= 0.999, (m.coverage, m.coverage_strict)
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    assert not on_dug_reference(site.dig, poses, sample=0.2, shrink=0.2).any()


def _marked_in_turn(check: DigOrderCheck, poses: np.ndarray, last: np.ndarray, offset: int) -> np.ndarray:
    """The reach array by marking the poses one after another (:meth:`DigOrderCheck.mark`)."""
    last = last.copy()
    for i, (x, y, yaw) in enumerate(poses):
        check.mark(last, x, y, yaw, offset + i)
    return last


@pytest.mark.parametrize("margin", [0.0, 0.15])
def test_prefix_reach_and_appended_verdicts_equal_marking_the_stands_in_turn(margin):
    """A prefix swept once and continued, ``appended_violations`` (scratch arrays, no
    copy) and ``stands_on_dug`` must give what marking the stands in turn gives - also
    with maybe-reached points (``margin``) and stands of an earlier area (``PRIOR``)."""
    from planning.dig_order.grid import AFTER as _AFTER
    from planning.dig_order.grid import UNREACHED

    area = box(0, 0, 24, 16)
    rng = np.random.default_rng(11)
    check = DigOrderCheck(M, area, sample=0.25, margin=margin, sure_margin=margin / 3)
    check.set_prior(np.array([[-3.0, 8.0, 0.0], [27.0, 4.0, math.pi]]))
    assert check.base is not None
    for _ in range(5):
        poses = np.column_stack([rng.uniform(0, 24, 16), rng.uniform(0, 16, 16), rng.uniform(-math.pi, math.pi, 16)])
        start = check.base.copy()
        ref = _marked_in_turn(check, poses, start, 0)
        assert np.array_equal(check.reach(poses), ref)
        for n0 in (0, 6, 15):
            prefix = check.reach(poses[:n0])
            assert np.array_equal(check.reach(poses[n0:], prefix, n0), ref)
            appended = _marked_in_turn(check, poses[n0:], prefix, _AFTER)
            want = np.array(
                [bool(((appended[u] != UNREACHED) & (appended[u] < _AFTER + k)).any()) for k, u in enumerate(check.under(*p) for p in poses[n0:])], dtype=bool
            )
            assert check.appended_violations(prefix, poses[n0:]).tolist() == want.tolist()
        bad, who = check.stands_on_dug(poses, ref)
        for i, p in enumerate(poses):
            li = ref[check.under(*p)]
            earlier = set(li[(li != UNREACHED) & (li < i)].tolist())
            assert bad[i] == bool(earlier) and who.get(i, set()) == earlier
