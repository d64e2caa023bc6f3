"""Navigation between base poses (planning/navigation): checked against geometry built here
(walls, pits, fences with known coordinates) and shapely, never against the planner's own checker."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from planning.navigation import NavigationConfig, map_from_geometry, plan_leg, plan_leg_on_grid
from planning.navigation.check import recheck_states, resample
from planning.navigation.footprint import FootprintChecker
from planning.plan import Area, BasePose, Plan
from planning.workspace import footprint_half_extents, footprint_polygon, points_in_dig_zones
from sitemap.errors import SitemapError
from sitemap.machine import MachineProfile

REPO = Path(__file__).resolve().parents[1]
M = MachineProfile()
HL, HW = footprint_half_extents(M, margin=True)  # 2.8 x 1.8 m with the 0.3 m margin


def _footprints_hit(states: np.ndarray, geom, margin: bool = True) -> np.ndarray:
    """Which states' footprints overlap ``geom`` (shapely, from the machine profile)."""
    return np.array([footprint_polygon(M, x, y, a, margin=margin).buffer(-1e-6).intersects(geom) for x, y, a in states], dtype=bool)


# -- the raster checker is conservative against shapely, and tight away from obstacles -------------


def test_checker_never_accepts_a_footprint_shapely_sees_overlapping_a_blocked_cell():
    rng = np.random.default_rng(7)
    obstacles = shapely.union_all(
        [box(x, y, x + w, y + h) for x, y, w, h in zip(rng.uniform(-15, 12, 12), rng.uniform(-15, 12, 12), rng.uniform(0.1, 3, 12), rng.uniform(0.1, 3, 12))]
    )
    nav = map_from_geometry((-20, -20, 20, 20), 0.1, obstacles=obstacles)
    check = FootprintChecker(nav, (HL, HW), footprint_half_extents(M, margin=False))
    states = np.column_stack([rng.uniform(-16, 16, 1500), rng.uniform(-16, 16, 1500), rng.uniform(-math.pi, math.pi, 1500)])
    ok = np.array([check(*s) is None for s in states])
    truth_hit = _footprints_hit(states, obstacles)
    assert not (ok & truth_hit).any()  # never valid where shapely sees a collision
    # Tight: a footprint at least a cell diagonal clear of every obstacle is accepted.
    clear = np.array([not footprint_polygon(M, x, y, a).buffer(0.15).intersects(obstacles) for x, y, a in states])
    assert ok[clear].all() and clear.sum() > 300


def test_a_stand_flush_against_a_wall_is_valid_and_one_a_centimetre_into_it_is_not():
    # A building edge off the cell lattice: the 0.1 m raster blocks the cells it touches,
    # so only the exact test against the polygon accepts the flush stand.
    wall = box(-10.0, 3.537, 10.0, 12.0)
    nav = map_from_geometry((-20, -20, 20, 20), 0.1, obstacles=wall)
    check = FootprintChecker(nav, (HL, HW), footprint_half_extents(M, margin=False))
    assert check(0.0, 3.537 - HW, 0.0) is None  # the margin's edge on the wall
    assert check(0.0, 3.537 - HW + 0.01, 0.0) == "blocked"
    # Backing away along the wall: the direct curve, every state flush, re-checked by shapely.
    res = plan_leg(nav, (0.0, 3.537 - HW, 0.0), (-3.0, 3.537 - HW, 0.0), M)
    assert res.solved and res.method == "direct"
    assert recheck_states(res.states, nav, None, M, 0.15).invalid == 0


def test_an_unsolved_leg_says_when_a_stand_is_flush_against_a_wall():
    # The goal's side along the wall: reachable only by driving straight along it.
    wall = box(-10.0, 3.537, 10.0, 12.0)
    nav = map_from_geometry((-20, -20, 20, 20), 0.1, obstacles=wall)
    cfg = NavigationConfig(trials=1, max_iterations=50, connect_trials=0)  # the budget leaves it unsolved: the message is the test
    res = plan_leg(nav, (-4.0, -2.0, 0.5), (4.0, 3.537 - HW, 0.0), M, cfg)
    assert not res.solved and res.reason.endswith("(goal stand flush against an obstacle, dug ground or the map's edge)")
    res = plan_leg(nav, (-4.0, -2.0, 0.5), (4.0, 3.537 - HW - 0.05, 0.0), M, cfg)
    assert res.solved or "flush" not in res.reason


def test_checker_rejects_footprints_leaving_the_map():
    nav = map_from_geometry((0, 0, 20, 20), 0.1)
    check = FootprintChecker(nav, (HL, HW), footprint_half_extents(M, margin=False))
    assert check(10, 10, 0.3) is None
    assert check(10, HW - 0.05, 0.0) == "off_map"  # the margin pokes out at the bottom edge
    assert check(HL + 0.05, 10, 0.0) is None


# -- one leg -----------------------------------------------------------------------------------------------


def test_straight_backup_is_the_reeds_shepp_segment_driven_in_reverse():
    nav = map_from_geometry((-20, -20, 20, 20), 0.1)
    res = plan_leg(nav, (0.0, 0.0, 0.0), (-2.5, 0.0, 0.0), M)
    assert res.solved and res.method == "direct"
    assert res.length_m == pytest.approx(2.5) and res.reeds_shepp_m == pytest.approx(2.5)
    assert res.reverse.all()
    np.testing.assert_allclose(res.states[:, 1:], 0.0, atol=1e-9)
    assert np.diff(res.states[:, 0]).max() < 0 and np.abs(np.diff(res.states[:, 0])).max() <= 0.25 + 1e-9
    # eq. 9 with no dug ground: α_n per metre.
    assert res.cost == pytest.approx(10.0 * 2.5, rel=1e-6)


@pytest.mark.slow  # RRT* / the global planner: seconds of CPU, minutes on a loaded machine
def test_rrtstar_goes_round_a_wall_and_is_never_shorter_than_reeds_shepp():
    wall = box(-1.0, -8.0, 1.0, 30.0)  # the way round is below y = -8
    nav = map_from_geometry((-25, -25, 25, 25), 0.1, obstacles=wall)
    res = plan_leg(nav, (-10.0, 0.0, 0.0), (10.0, 0.0, 0.0), M, NavigationConfig(max_iterations=800, time_budget_s=20))
    assert res.solved and res.method == "rrtstar", res.reason
    dense = resample(res.states, 0.05)
    assert not _footprints_hit(dense, wall).any()
    assert dense[:, 1].min() < -8.0 - HW + 0.01  # the whole footprint passed below the wall's end
    assert res.length_m >= res.reeds_shepp_m - 1e-9
    # The independent re-check agrees: zero invalid states.
    assert recheck_states(res.states, nav, None, M, 0.15).invalid == 0
    # Forward/reverse flags agree with the motion between states.
    d = np.diff(res.states[:, :2], axis=0)
    along = d[:, 0] * np.cos(res.states[:-1, 2]) + d[:, 1] * np.sin(res.states[:-1, 2])
    assert ((along < 0) == res.reverse[:-1])[np.abs(along) > 0.05].all()


def test_invalid_start_or_goal_is_reported_not_raised():
    wall = box(-1.0, -8.0, 1.0, 30.0)
    nav = map_from_geometry((-25, -25, 25, 25), 0.1, obstacles=wall)
    res = plan_leg(nav, (0.0, 0.0, 0.0), (10.0, 0.0, 0.0), M)
    assert not res.solved and res.reason.startswith("start pose invalid") and "obstacle" in res.reason
    res = plan_leg(nav, (10.0, 0.0, 0.0), (24.5, 0.0, 0.0), M)
    assert not res.solved and res.reason == "goal pose invalid: footprint off the map"


def test_live_grid_call_avoids_a_pile_and_marks_dug_ground():
    res_m = 0.2
    occ = np.zeros((150, 150), dtype=np.uint8)  # 30 x 30 m, x0 = 0, top y = 30
    occ[60:90, 60:90] = 1  # a pile at x, y in [12, 18]
    dug = np.zeros_like(occ, dtype=bool)
    dug[0:30, :] = True  # y in [24, 30]: the pit
    res = plan_leg_on_grid(occ, (0.0, 30.0, res_m), (6.0, 15.0, 0.0), (24.0, 15.0, 0.0), dug=dug)
    assert res.solved, res.reason
    pile, pit = box(12, 12, 18, 18), box(0, 24, 30, 30)
    dense = resample(res.states, 0.05)
    assert not _footprints_hit(dense, pile).any()
    assert not _footprints_hit(dense, pit, margin=False).any()
    with pytest.raises(SitemapError, match="2-D"):
        plan_leg_on_grid(np.zeros(5), (0, 0, 1), (0, 0, 0), (1, 1, 0))


# -- the ground dug before a leg: planning.dig_order's, near the leg ------------------------------------------


def test_legs_read_the_dug_before_region_of_the_dig_order_near_each_leg():
    from affine import Affine
    from pyproj import CRS

    from planning.dig_order.plan import compute_patches, dug_before
    from planning.navigation.legs import _DugNear

    plan = Plan(CRS.from_epsg(32632), Affine(0.1, 0, 0, 0, -0.1, 10), (200, 300), M, areas=[Area(0, box(0, -6, 30, 6), 0.0, 0.0)])
    plan.base_poses = [BasePose(i, x, 0.0, 0.0, 0, 0, 0) for i, x in enumerate([20.0, 17.5, 15.0])]
    for p, g in zip(plan.base_poses, compute_patches(plan)):
        p.dig_patch = g
    assert dug_before(plan, 0).is_empty  # nothing is dug before the first stand
    # Monte Carlo with the exact sector test: a point is dug before stand 2 iff stand 0 or 1 reaches it and stand 2 does not.
    rng = np.random.default_rng(3)
    px, py = rng.uniform(0, 30, 20000), rng.uniform(-6, 6, 20000)
    early = points_in_dig_zones(M, 20.0, 0, 0, px, py) | points_in_dig_zones(M, 17.5, 0, 0, px, py)
    truth_xy = early & ~points_in_dig_zones(M, 15.0, 0, 0, px, py)
    assert (shapely.contains_xy(dug_before(plan, 2), px, py) != truth_xy).mean() < 0.003  # polygon arcs vs exact sectors
    near = _DugNear(plan)
    assert near(0, (0, -10, 30, 10)) is None
    for bounds in [(0, -10, 30, 10), (16, -10, 30, 0)]:
        truth = shapely.clip_by_rect(dug_before(plan, 2), *bounds)
        assert truth.area > 0.1 and near(2, bounds).symmetric_difference(truth).area < 1e-6


# -- reproducibility: a leg's path depends on the seed and the leg, not on what ran before ----------------------

_LEG = """
import json
from shapely.geometry import box
from planning.navigation import NavigationConfig, map_from_geometry, plan_leg
nav = map_from_geometry((-15, -15, 15, 15), 0.1, obstacles=box(-1.0, 4.0, 1.0, 6.0))
cfg = NavigationConfig(seed=5, direct_first=False, trials=1, max_iterations=150, converge_iterations=10000, region_margins_m=[3.0])
r = plan_leg(nav, (0.0, 0.0, 0.0), (4.0, 2.0, 0.0), cfg=cfg)
print(json.dumps(r.as_dict()["states"]))
"""


def test_same_leg_same_path_whatever_ran_before():
    # A shift forward and sideways by RRT* (the direct curve off): three runs in one process, another
    # leg between them; iteration-counted stops make the runs identical on any load.
    nav = map_from_geometry((-15, -15, 15, 15), 0.1, obstacles=box(-1.0, 4.0, 1.0, 6.0))
    cfg = NavigationConfig(seed=3, direct_first=False, trials=1, max_iterations=150, converge_iterations=10000, region_margins_m=[3.0])
    first = plan_leg(nav, (0.0, 0.0, 0.0), (4.0, 2.0, 0.0), M, cfg)
    other = plan_leg(nav, (0.0, 0.0, 0.0), (2.0, 0.0, 0.5), M, cfg)
    again = plan_leg(nav, (0.0, 0.0, 0.0), (4.0, 2.0, 0.0), M, cfg)
    assert first.solved and other.solved and first.method == "rrtstar"
    assert first.iterations == again.iterations == 150 and first.time_capped == again.time_capped == 0
    np.testing.assert_array_equal(first.states, again.states)
    np.testing.assert_array_equal(first.reverse, again.reverse)


def test_the_safety_cap_is_reported_when_it_stops_a_trial():
    wall = box(-1.0, -8.0, 1.0, 30.0)
    nav = map_from_geometry((-25, -25, 25, 25), 0.1, obstacles=wall)
    res = plan_leg(nav, (-10.0, 0.0, 0.0), (10.0, 0.0, 0.0), M, NavigationConfig(trials=2, time_budget_s=1e-4, connect_trials=0))
    assert not res.solved and res.time_capped == 2 and 0 < res.iterations < 2 * 1500
    assert "2 stopped by the 0.0001 s cap" in res.reason


@pytest.mark.slow
def test_same_seed_same_path_in_two_processes():
    # Both processes at once: most of their time is the imports.
    env = {"PYTHONPATH": str(REPO), "PATH": ""}
    procs = [subprocess.Popen([sys.executable, "-c", _LEG], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err
    assert json.loads(outs[0][0]) == json.loads(outs[1][0]) != []


# -- `sitemap plan` with paths on a generated site ---------------------------------------------------------------


def _run(args: list[str]):
    from typer.testing import CliRunner

    from pipelines.cli import app

    return CliRunner().invoke(app, args)


# A bounded RRT* keeps the CLI tests quick; a leg it cannot solve is allowed (and checked below),
# without the RRT-Connect fallback and the re-plans (tests/test_navigation_boxed.py tests those).
NAV_YAML = "navigation:\n  trials: 2\n  max_iterations: 600\n  connect_trials: 0\n  replan_alternatives: 0\n"


def _config(d: Path) -> str:
    p = d / "nav.yaml"
    p.write_text(NAV_YAML)
    return str(p)


@pytest.fixture(scope="module")
def pit_plan(tmp_path_factory):
    from tests.test_plan_io import pit_site

    d = tmp_path_factory.mktemp("nav")
    pit_site(d)
    res = _run(["plan", "--site", str(d), "--quiet", "--allow-partial", "--config", _config(d)])
    assert res.exit_code == 0, res.output
    return d


@pytest.mark.slow  # RRT* / the global planner: seconds of CPU, minutes on a loaded machine
def test_plan_legs_avoid_the_fence_and_the_ground_dug_before_them(pit_plan: Path):
    from tests.test_plan_io import E0, N0, PIT

    doc = json.loads((pit_plan / "plan" / "paths.json").read_text())
    plan = json.loads((pit_plan / "plan" / "plan.json").read_text())
    poses = plan["base_poses"]
    assert plan["schema_version"] == "1.2.0" and plan["paths"]["file"] == "paths.json"
    assert len(doc["legs"]) == len(poses) - 1 == plan["paths"]["legs"]
    assert plan["paths"]["solved"] == sum(leg["solved"] for leg in doc["legs"])
    # Every leg along a lane (backing up by the pose spacing) is solved; any other leg is
    # solved or says why not.
    lane = [leg for leg in doc["legs"] if poses[leg["from"]]["lane_id"] == poses[leg["to"]]["lane_id"]]
    assert lane and all(leg["solved"] for leg in lane)
    assert all(leg["reason"] for leg in doc["legs"] if not leg["solved"])
    assert isinstance(doc["seed"], int) and doc["summary"]["recheck"]["invalid"] == 0
    fence = box(E0 - 3, N0 + PIT[1] + 2.5, E0 + PIT[0] + 3, N0 + PIT[1] + 2.9)
    # Dug ground from the exact sector test on a 0.1 m lattice of the pit (independent of dug_before).
    gx, gy = np.meshgrid(np.arange(E0 + 0.05, E0 + PIT[0], 0.1), np.arange(N0 + 0.05, N0 + PIT[1], 0.1))
    gx, gy = gx.ravel(), gy.ravel()
    reach = np.array([points_in_dig_zones(M, p["x_m"], p["y_m"], p["yaw_rad"], gx, gy) for p in poses])
    last = np.where(reach.any(axis=0), len(poses) - 1 - np.argmax(reach[::-1], axis=0), -1)
    hl0, hw0 = footprint_half_extents(M, margin=False)
    tol = 0.15  # NavigationConfig.dug_tolerance_m: the footprint may reach this far over the pit's crest
    for leg in doc["legs"]:
        assert leg["from"] + 1 == leg["to"]
        if not leg["solved"]:
            continue
        s = np.array([[q["x_m"], q["y_m"], q["yaw_rad"]] for q in leg["states"]])
        a, b = poses[leg["from"]], poses[leg["to"]]
        assert np.allclose(s[0], [a["x_m"], a["y_m"], a["yaw_rad"]]) and np.allclose(s[-1], [b["x_m"], b["y_m"], b["yaw_rad"]])
        assert leg["length_m"] >= math.dist((a["x_m"], a["y_m"]), (b["x_m"], b["y_m"])) - 1e-6
        dense = resample(s, 0.05)
        assert not _footprints_hit(dense, fence).any()
        dug_pts = (last >= 0) & (last < leg["to"])
        pts = shapely.points(gx[dug_pts], gy[dug_pts])
        for x, y, yaw in dense[::2]:
            foot = footprint_polygon(M, x, y, yaw, margin=False).buffer(-tol)
            assert not shapely.contains(foot, pts).any()
    gj = json.loads((pit_plan / "plan" / "plan.geojson").read_text())
    legs = [f for f in gj["features"] if f["properties"].get("kind") == "leg"]
    assert legs and {f["properties"]["stroke"] for f in legs} <= {"#2ca02c", "#d62728"}
    assert "Navigation paths" in (pit_plan / "plan" / "plan.kml").read_text()


@pytest.mark.slow  # RRT* / the global planner: seconds of CPU, minutes on a loaded machine
def test_no_paths_skips_them(tmp_path: Path):
    from tests.test_plan_io import pit_site

    pit_site(tmp_path)
    res = _run(["plan", "--site", str(tmp_path), "--quiet", "--no-paths"])
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "plan" / "paths.json").exists()
    assert "paths" not in json.loads((tmp_path / "plan" / "plan.json").read_text())


@pytest.mark.slow  # RRT* / the global planner: seconds of CPU, minutes on a loaded machine
def test_an_unsolved_leg_is_named_exit_2_and_nothing_is_written_unless_allow_partial(tmp_path: Path, monkeypatch):
    import planning.navigation.legs as legs_mod
    from planning.navigation.planner import LegResult
    from tests.test_plan_io import pit_site

    real = legs_mod.plan_leg
    first_start = []

    def blocked_first(nav, start, goal, machine=None, cfg=None, rrt=True):
        first_start[:] = first_start or [start]
        if start == first_start[0]:  # leg 0 only
            return LegResult(solved=False, reason="goal pose invalid: footprint on an obstacle or no-drive ground")
        return real(nav, start, goal, machine, cfg, rrt)

    monkeypatch.setattr(legs_mod, "plan_leg", blocked_first)
    pit_site(tmp_path)
    cfg = _config(tmp_path)
    res = _run(["plan", "--site", str(tmp_path), "--config", cfg])
    assert res.exit_code == 2
    assert "leg 0 -> 1" in res.output and "goal pose invalid" in res.output
    assert not (tmp_path / "plan").exists() or not any((tmp_path / "plan").iterdir())
    res = _run(["plan", "--site", str(tmp_path), "--allow-partial", "--quiet", "--config", cfg])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "plan" / "paths.json").read_text())
    assert doc["legs"][0]["solved"] is False and doc["legs"][0]["reason"].startswith("goal pose invalid")
    plan = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert plan["paths"]["solved"] == sum(leg["solved"] for leg in doc["legs"]) < plan["paths"]["legs"]
    assert any("leg 0 -> 1" in w for w in plan["warnings"])


def test_old_plan_json_without_paths_still_reads(tmp_path: Path):
    from affine import Affine
    from pyproj import CRS

    from planning.io.plan_json import from_json, plan_to_dict
    from tests.test_plan_io import pit_site  # noqa: F401 - same fixtures module

    plan = Plan(CRS.from_epsg(32632), Affine(0.1, 0, 0, 0, -0.1, 10), (200, 300), M, areas=[Area(0, box(0, 0, 5, 5), 0.0, 0.0)])
    doc = plan_to_dict(plan)
    doc["schema_version"] = "1.0.0"
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(doc))
    assert from_json(p).paths is None


@pytest.mark.slow  # the global planner and every leg of three sites
def test_sitemap_bench_paths_adds_the_navigation_block(tmp_path: Path):
    from tests.test_bench_cli import _bench, three_footprints

    out = tmp_path / "r.json"
    res = _bench([str(three_footprints(tmp_path)), "--dataset", "exterior", "--workers", "1", "--no-compare", "--paths", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    nav = json.loads(out.read_text())["navigation"]
    assert {"legs", "leg_success_rate", "invalid_states", "plan_time_s", "length_over_reeds_shepp", "failures"} <= set(nav)
    assert {"median", "max"} <= set(nav["plan_time_s"]) and "median" in nav["length_over_reeds_shepp"]
    assert nav["legs"] > 10 and nav["invalid_states"] == 0 and nav["checked_states"] > nav["legs"]
    assert nav["length_over_reeds_shepp"]["median"] >= 1.0 - 1e-9
    assert len(nav["failures"]) == round(nav["legs"] * (1 - nav["leg_success_rate"]))


# -- the simulated surface of `sitemap excavate` ---------------------------------------------------------------


def test_a_pile_on_the_straight_line_between_two_poses_is_driven_round_and_the_pit_kept_off():
    from planning.navigation.surface import SurfaceLegs

    nav = map_from_geometry((0, 0, 30, 30), 0.1)  # the static layers: open ground
    h0 = np.zeros(nav.shape)
    h = h0.copy()
    h[120:180, 120:180] = 1.0  # a 1 m pile at x, y in [12, 18], on the line y = 15
    h[:60, :] -= 1.5  # the pit, y in [24, 30]
    poses = np.array([[6.0, 15.0, 0.0], [24.0, 15.0, 0.0]])
    legs = SurfaceLegs(nav, h0, poses, M, NavigationConfig(seed=1))
    leg = legs.after_pose(0, h)
    assert legs.after_pose(1, h) is None  # the last pose has no leg
    res = leg.result
    assert res.solved and res.method == "rrtstar", res.reason
    dense = resample(res.states, 0.05)
    assert not _footprints_hit(dense, box(12, 12, 18, 18)).any()  # round the pile, margin included
    assert not _footprints_hit(dense, box(0, 24 + 0.15, 30, 30), margin=False).any()  # off the pit (but its crest tolerance)
    assert legs.checked.invalid == 0 and legs.checked.states == len(dense)
    # Without the pile the same leg is the straight line.
    flat = SurfaceLegs(nav, h0, poses, M, NavigationConfig(seed=1)).after_pose(0, np.where(h > 0, 0.0, h)).result
    assert flat.method == "direct" and flat.length_m == pytest.approx(18.0)
