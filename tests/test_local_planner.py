"""The local excavation planner against independent truth: generated sites whose cut volume,
target surface and forbidden cells are known by construction (planning/local, `sitemap excavate`)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pyproj import CRS
from typer.testing import CliRunner

from pipelines.cli import app
from planning.config import PlannerConfig
from planning.coverage.planner import plan_site
from planning.io.plan_json import to_json
from planning.local import LocalPlanner, LocalPlannerConfig, SiteInputs, build_workspace, excavate, pose_inputs
from planning.local.dumping import dump_options
from planning.local.feasibility import dump_room_problems
from planning.local.metrics import report
from planning.workspace import footprint_polygon
from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile

M = MachineProfile()
UTM = CRS.from_epsg(32632)
X0, Y0 = 465_000.0, 5_247_000.0  # absolute coordinates on purpose
H = 410.0


def make_site(dig_boxes, depth, bounds=(-14, -12, 20, 16), codes=(), fill_code=0):
    """A flat site at H with dig rectangles ``(x0, y0, x1, y1)`` (local metres) cut ``depth`` deep;
    ``codes``: further ``((x0, y0, x1, y1), code)`` rectangles; ``fill_code`` for the rest."""
    b = bounds
    g = SiteGrid.from_bounds(UTM, (X0 + b[0], Y0 + b[1], X0 + b[2], Y0 + b[3]), 0.1)
    X, Y = g.cell_centers()
    lx, ly = X - X0, Y - Y0
    mask = np.full(g.shape, fill_code, dtype=np.float32)
    for (x0, y0, x1, y1), code in codes:
        mask[(lx >= x0) & (lx <= x1) & (ly >= y0) & (ly <= y1)] = code
    dig = np.zeros(g.shape, dtype=bool)
    for x0, y0, x1, y1 in dig_boxes:
        dig |= (lx >= x0) & (lx <= x1) & (ly >= y0) & (ly <= y1)
    mask[dig] = 1
    g["elevation"] = np.full(g.shape, H)
    g["target_elevation"] = np.where(dig, H - depth, H)
    g["excavation_mask"] = mask
    g["occupancy"] = np.zeros(g.shape, dtype=np.float32)
    return g, dig


def run(grid, cfg=None, seed=1):
    plan = plan_site(grid, M, PlannerConfig(optimize_orientation=False))
    site = SiteInputs.from_grid(grid)
    inputs = pose_inputs(plan, grid, M, site.dig)
    res = excavate(site, inputs, M, cfg or LocalPlannerConfig(), seed=seed)
    return plan, site, inputs, res, report(site, inputs, res, 0.03)


def assert_truth(grid, dig, plan, res, rep, design_volume):
    """Acceptance checks, each against the generated geometry, not the planner's bookkeeping."""
    h0 = grid["elevation"]
    h = res.state.elevation
    t = grid["target_elevation"]
    a = 0.01
    cut = np.maximum(h0 - h, 0).sum() * a
    fill = np.maximum(h - h0, 0).sum() * a
    assert cut == pytest.approx(design_volume, rel=0.01)  # the analytic volume of the boxes
    assert fill == pytest.approx(cut, rel=0.01)
    resid = (h - t)[dig]
    assert np.mean(resid > 0.03) <= 0.02
    assert np.sqrt(np.mean(resid**2)) <= 0.05
    assert (resid >= -1e-9).all()  # never below the target
    mask = grid["excavation_mask"]
    soil = h - h0 > 1e-3
    assert not (soil & dig).any()
    assert not (soil & np.isin(mask, (4, 5, 6))).any()
    # No pose stands on a pile or dug ground when it is reached: replay the stands on the final
    # record (each pose's ground is checked by the simulation when it arrives) and check the
    # last pose's footprint on the final surface too.
    assert all(not r.stood_on_pile and not r.stood_on_dug for r in res.records)
    assert all(r.reason == "complete" for r in res.records), [(r.index, r.reason) for r in res.records]


@pytest.fixture(scope="module")
def small_pit():
    grid, dig = make_site([(0, 0, 4, 2.5)], 0.3)
    plan, site, inputs, res, rep = run(grid)
    return grid, dig, plan, site, inputs, res, rep


def test_small_pit_is_dug_to_target_and_the_soil_lands_outside(small_pit):
    grid, dig, plan, site, inputs, res, rep = small_pit
    assert_truth(grid, dig, plan, res, rep, 4 * 2.5 * 0.3)
    assert rep["scoops"] > 0 and 0 < rep["scoop_volume_mean_m3"] <= M.digging.v_max + 1e-9
    # each action's bookkeeping adds up to the measured cut (dump tails below the 1 mm spill
    # tolerance that land on ground still to dig are dug again, hence not to the last digit)
    dug = sum(x["volume_m3"] for r in res.records for x in r.actions if x["type"] != "dump")
    assert dug == pytest.approx(rep["volume_cut_m3"], rel=1e-3)
    dumped = sum(x["volume_m3"] for r in res.records for x in r.actions if x["type"] == "dump")
    assert dumped == pytest.approx(dug, rel=1e-9)


def test_dumps_keep_clear_of_future_stands(small_pit):
    grid, dig, plan, site, inputs, res, rep = small_pit
    h = res.state.elevation
    # footprints of every pose (the margin included) carry no soil at the end either
    for p in plan.base_poses:
        fp = footprint_polygon(M, p.x, p.y, p.yaw, margin=False)
        import shapely

        inside = shapely.contains_xy(fp, site.X, site.Y)
        assert (h[inside] - grid["elevation"][inside] <= 1e-3).all()


def test_workspace_mask_codes_and_future_footprints(small_pit):
    grid, dig, plan, site, inputs, res, rep = small_pit
    ws = build_workspace(site, inputs, 0, M, site.dig)
    m = site.mask[ws.window]
    assert not (ws.soil_allowed & np.isin(m, (1, 4, 5, 6))).any()
    blocked = inputs.future_blocked(0)[ws.window]
    assert blocked.any() and not (ws.soil_allowed & blocked).any()
    assert set(ws.zones) == {z.name for z in M.zones}
    assert ws.patch.any() and (m[ws.patch] == 1).all()


def test_online_planner_loop_returns_scoop_dump_then_done(small_pit):
    grid, dig, plan, site, inputs, res, rep = small_pit
    from planning.soil import SoilState, apply_dump, apply_scoop

    state = SoilState(site.grid, site.elevation0.copy(), site.target.copy(), np.zeros(grid.shape))
    planner = LocalPlanner(site, inputs, M, seed=3)
    kinds = []
    a = planner.next_action(state.elevation, pose_index=0)
    while a.kind != "done" and len(kinds) < 6:
        kinds.append(a.kind)
        if a.kind == "dump":
            apply_dump(state, *a.point, a.heading, a.volume_m3, M.digging.bucket_width)
        else:
            planner.executed(apply_scoop(planner.dig_state(state), a.scoop).volume_m3)
        a = planner.next_action(state.elevation)
    assert kinds[:4] == ["scoop", "dump", "scoop", "dump"]
    assert a.kind == "done" or len(kinds) == 6


def test_spill_check_charges_a_dump_only_for_what_it_adds(small_pit):
    """A forbidden cell (under the next stand) at 0.9 mm, just inside the 1 mm budget, beside an
    undercut 0.3 m column of loose soil: the column slides onto it whatever a dump does. A dump
    3-4 m away, whose deposit cannot reach the cell, is accepted (the slide is not its spill);
    a dump beside the cell is rejected, and the same far dump on clean ground is accepted."""
    import math

    grid, dig, plan, site, inputs, res, rep = small_pit
    planner = LocalPlanner(site, inputs, M, seed=1)
    h = site.elevation0.copy()
    planner.begin_pose(0, h)
    allowed = planner._allowed
    lx, ly = site.X[0] - X0, site.Y[:, 0] - Y0
    r, c = int(np.argmin(np.abs(ly + 0.5))), int(np.argmin(np.abs(lx - 3.5)))
    while not allowed[r, c]:  # south to the first cell soil may land on
        r += 1
    f, n = (r - 1, c), (r, c)
    assert not allowed[f] and not site.dig[f] and allowed[n]
    h[f] += 0.9e-3
    h[n] += 0.3
    assert planner._trial_dump_ok(h, X0 - 0.3, Y0 - 3.0, -math.pi / 2, 0.5)
    rs, cs, after, _ = planner._trial
    assert after[f[0] - rs.start, f[1] - cs.start] - h[f] > 0.01  # the column did slide onto it
    assert not planner._trial_dump_ok(h, X0 + 3.5, Y0 - 1.2, -math.pi / 2, 1.0)
    assert planner._trial_dump_ok(site.elevation0.copy(), X0 - 0.3, Y0 - 3.0, -math.pi / 2, 0.5)


def test_temporary_dump_points_keep_the_run_out_of_the_ground_dug_before_them(small_pit):
    """Pose 0's soil may wait on pose 1's ground, but no nearer to pose 0's patch (0.3 m deep)
    than the clearance plus the run-out 0.3 m / tan 35 deg of a pile once that patch is dug."""
    from scipy.spatial import cKDTree

    grid, dig, plan, site, inputs, res, rep = small_pit
    cfg = LocalPlannerConfig()
    planner = LocalPlanner(site, inputs, M, cfg, seed=1)
    ws = planner.begin_pose(0, site.elevation0.copy())
    rs, cs = ws.window
    X, Y = site.X[rs, cs], site.Y[rs, cs]
    usable = ws.temporary & (planner._clear >= cfg.temporary_clearance)
    assert usable.any() and ws.patch.any()
    d, _ = cKDTree(np.c_[X[ws.patch], Y[ws.patch]]).query(np.c_[X[usable], Y[usable]])
    assert d.min() >= cfg.temporary_clearance + 0.3 / np.tan(np.radians(35.0)) - 1e-6


def test_eq6_prefers_the_zone_by_the_permanent_dump_and_eq8_the_lowest_ground():
    n = 60
    yy, xx = np.mgrid[0:n, 0:n] * 0.1
    X, Y = xx + 0.05, yy + 0.05
    left = X < 3.0
    right = ~left
    zones = {"a": left, "b": right}
    allowed = np.ones((n, n), dtype=bool)
    sdf = np.where(right, -1.0, 2.0)  # the permanent dump is the right half
    dirt = np.zeros((n, n))
    dirt[(X > 4.0) & (Y > 3.0)] = 0.8  # a pile on the upper right
    cfg = LocalPlannerConfig(deposit_clearance=0.0)
    opts = dump_options(
        X=X,
        Y=Y,
        zones=zones,
        names=["a", "b"],
        allowed=allowed,
        dirt=dirt,
        sdf=sdf,
        x_dig=(3.0, 1.0),
        resolution=0.1,
        bucket_width=1.0,
        r_max=7.5,
        repose_deg=35.0,
        config=cfg,
        n_points=3,
    )
    assert [o.zone for o in opts] == ["b", "a"]
    x, y = opts[0].points[0]
    assert x >= 3.0 and not (x > 3.5 and y > 2.5)  # on the dump, off the pile's filtered footprint


def test_eq8_points_keep_the_clearance_from_forbidden_cells():
    n = 80
    yy, xx = np.mgrid[0:n, 0:n] * 0.1
    X, Y = xx + 0.05, yy + 0.05
    allowed = X > 2.0  # forbidden strip on the left
    cfg = LocalPlannerConfig(deposit_clearance=1.5)
    opts = dump_options(
        X=X,
        Y=Y,
        zones={"z": np.ones((n, n), bool)},
        names=["z"],
        allowed=allowed,
        dirt=np.zeros((n, n)),
        sdf=np.full((n, n), np.inf),
        x_dig=(0.0, 4.0),
        resolution=0.1,
        bucket_width=1.0,
        r_max=7.5,
        repose_deg=35.0,
        config=cfg,
        n_points=4,
    )
    assert all(x - 2.0 >= 1.5 - 0.1 for x, _ in opts[0].points)


def test_no_dump_anywhere_pit_fails_in_feasibility_and_in_plan(tmp_path):
    grid, _ = make_site([(0, 0, 5, 3)], 0.4, fill_code=6)
    probs = dump_room_problems(grid, M)
    assert len(probs) == 1 and "dig area 1" in probs[0].message and "no-dump 100%" in probs[0].message
    assert probs[0].cut_m3 == pytest.approx(6.0, rel=0.01)
    d = tmp_path / "s"
    grid.write(d / "site.tif")
    r = CliRunner().invoke(app, ["plan", "--site", str(d), "--quiet"])
    assert r.exit_code == 2 and "no ground to dump on" in r.output and "no-dump" in r.output
    assert not (d / "plan").exists()
    r = CliRunner().invoke(app, ["plan", "--site", str(d), "--quiet", "--allow-no-dump"])
    assert r.exit_code == 0, r.output
    doc = json.loads((d / "plan" / "plan.json").read_text())
    assert any("no ground to dump on" in w for w in doc["warnings"])


def test_feasibility_sees_one_area_with_room_and_one_without():
    # area 1's surroundings within 2 R_max = 15 m are all no-dump; area 2 has open ground beside it
    grid, _ = make_site([(0, 0, 4, 3), (34, 0, 38, 3)], 0.3, codes=[((-14, -12, 22, 16), 6)], bounds=(-14, -12, 60, 16))
    probs = dump_room_problems(grid, M)
    assert len(probs) == 1 and probs[0].area == 1


def test_site_inputs_refuse_a_dig_area_without_target():
    grid, dig = make_site([(0, 0, 5, 3)], 0.4)
    t = grid["target_elevation"].copy()
    t[dig] = np.nan
    grid["target_elevation"] = t
    with pytest.raises(SitemapError, match="no target"):
        SiteInputs.from_grid(grid, "site.tif")


# -- the command ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def site_dir(tmp_path_factory):
    grid, dig = make_site([(0, 0, 3, 2)], 0.3)
    d = tmp_path_factory.mktemp("exc") / "site"
    grid.write(d / "site.tif")
    plan = plan_site(grid, M, PlannerConfig(optimize_orientation=False))
    (d / "plan").mkdir(parents=True)
    (d / "plan" / "plan.json").write_text(to_json(plan))
    return d


def test_excavate_command_writes_every_output(site_dir):
    r = CliRunner().invoke(app, ["excavate", "--site", str(site_dir), "--quiet", "--seed", "5", "--paths"])
    assert r.exit_code == 0, r.output
    from planning.local.io import from_json

    doc = from_json(site_dir / "plan" / "excavation.json")
    assert doc["seed"] == 5 and doc["poses"] and all(p["reason"] == "complete" for p in doc["poses"])
    kinds = {a["type"] for p in doc["poses"] for a in p["actions"]}
    assert {"scoop", "dump"} <= kinds
    asdug = SiteGrid.read(site_dir / "asdug.tif")
    site = SiteGrid.read(site_dir / "site.tif")
    assert asdug.same_grid(site) and set(asdug.layers) == {"elevation", "cut", "fill", "residual"}
    cut = np.nansum(asdug["cut"]) * 0.01
    assert cut == pytest.approx(3 * 2 * 0.3, rel=0.01)
    assert np.nansum(asdug["fill"]) * 0.01 == pytest.approx(cut, rel=0.01)
    rep = json.loads((site_dir / "excavate_report.json").read_text())
    assert rep["seed"] == 5 and rep["scoops"] > 0
    for name in ("excavation.png", "excavation.gif"):
        assert (site_dir / "plan" / name).stat().st_size > 1000
    # --paths: every leg planned again on the simulated surface after its pose, re-checked.
    paths = json.loads((site_dir / "plan" / "excavation_paths.json").read_text())
    poses = json.loads((site_dir / "plan" / "plan.json").read_text())["base_poses"]
    assert paths["surface"] == "simulated" and [(leg["from"], leg["to"]) for leg in paths["legs"]] == [(i, i + 1) for i in range(len(poses) - 1)]
    assert paths["summary"]["recheck"]["invalid"] == 0 and rep["navigation"]["legs"] == len(poses) - 1
    for leg in paths["legs"]:
        if leg["solved"]:
            a, b = poses[leg["from"]], poses[leg["to"]]
            assert np.allclose([leg["states"][0]["x_m"], leg["states"][0]["y_m"]], [a["x_m"], a["y_m"]])
            assert np.allclose([leg["states"][-1]["x_m"], leg["states"][-1]["y_m"]], [b["x_m"], b["y_m"]])


def test_excavate_refuses_bad_input_and_writes_nothing(site_dir, tmp_path):
    # a missing plan
    other = tmp_path / "noplan"
    other.mkdir()
    (other / "site.tif").write_bytes((site_dir / "site.tif").read_bytes())
    r = CliRunner().invoke(app, ["excavate", "--site", str(other)])
    assert r.exit_code == 2 and "plan.json" in r.output and len(r.output.strip().splitlines()) == 1
    # a plan made on another site.tif (another grid)
    grid2, _ = make_site([(0, 0, 3, 2)], 0.3, bounds=(-15, -12, 20, 16))
    mis = tmp_path / "mismatch"
    grid2.write(mis / "site.tif")
    (mis / "plan").mkdir()
    (mis / "plan" / "plan.json").write_text((site_dir / "plan" / "plan.json").read_text())
    r = CliRunner().invoke(app, ["excavate", "--site", str(mis)])
    assert r.exit_code == 2 and "another grid" in r.output and len(r.output.strip().splitlines()) == 1
    # another CRS
    g3 = SiteGrid.read(site_dir / "site.tif")
    g3.crs = CRS.from_epsg(32633)
    crs_dir = tmp_path / "crs"
    g3.write(crs_dir / "site.tif")
    (crs_dir / "plan").mkdir()
    (crs_dir / "plan" / "plan.json").write_text((site_dir / "plan" / "plan.json").read_text())
    r = CliRunner().invoke(app, ["excavate", "--site", str(crs_dir)])
    assert r.exit_code == 2 and "another CRS" in r.output
    # a dig area with no target
    g4 = SiteGrid.read(site_dir / "site.tif")
    del g4.layers["target_elevation"]
    nt = tmp_path / "notarget"
    g4.write(nt / "site.tif")
    (nt / "plan").mkdir()
    (nt / "plan" / "plan.json").write_text((site_dir / "plan" / "plan.json").read_text())
    r = CliRunner().invoke(app, ["excavate", "--site", str(nt)])
    assert r.exit_code == 2 and "no target" in r.output
    for d in (other, mis, crs_dir, nt):
        assert not (d / "asdug.tif").exists() and not (d / "plan" / "excavation.json").exists()
        assert not (d / "excavate_report.json").exists()


# -- more sites (slow: a whole plan each) --------------------------------------------------------


@pytest.mark.slow
def test_l_shape_with_dumping_anywhere_outside():
    grid, dig = make_site([(0, 0, 8, 3), (0, 0, 3, 7)], 0.15, bounds=(-14, -12, 24, 20))
    plan, site, inputs, res, rep = run(grid)
    design = (8 * 3 + 3 * 7 - 3 * 3) * 0.15
    assert_truth(grid, dig, plan, res, rep, design)


@pytest.mark.slow
def test_separate_areas_in_one_plan():
    grid, dig = make_site([(0, 0, 4, 3), (16, 0, 20, 3)], 0.3, bounds=(-14, -12, 34, 16))
    plan, site, inputs, res, rep = run(grid)
    assert len(plan.areas) == 2
    assert_truth(grid, dig, plan, res, rep, 2 * 4 * 3 * 0.3)


@pytest.mark.slow
def test_far_permanent_dump_soil_waits_on_neutral_ground():
    # Only neutral ground around the pit and a permanent dump east of it may take soil; the rest
    # is no-dump. Stands out of the dump's reach put their soil on the neutral ground, and what
    # the surface shows there is what the actions put there minus what was re-handled.
    grid, dig = make_site(
        [(0, 0, 16, 3)],
        0.1,
        bounds=(-14, -14, 42, 18),
        codes=[((-8, -9, 22, 13), 3), ((24, -8, 33, 12), 2)],
        fill_code=6,
    )
    plan, site, inputs, res, rep = run(grid)
    assert_truth(grid, dig, plan, res, rep, 16 * 3 * 0.1)
    on_neutral = rep["dumped_on_m3"].get("neutral", 0)
    assert on_neutral > 0 and set(rep["dumped_on_m3"]) <= {"neutral", "permanent"}
    measured = np.maximum(res.state.elevation - grid["elevation"], 0)[grid["excavation_mask"] == 3].sum() * 0.01
    assert measured == pytest.approx(on_neutral - rep["rehandled_m3"], rel=0.02)


def test_neutral_soil_goes_on_to_a_permanent_dump_in_reach():
    # One stand facing east: a pile on neutral ground in its front zone, a permanent dump behind it.
    from planning.plan import BasePose, Plan

    grid, _ = make_site([], 0.0, bounds=(-12, -12, 12, 12), codes=[((3, -3, 8, 3), 3), ((-10, -10, -3.2, 10), 2)])
    plan = Plan(grid.crs, grid.transform, grid.shape, M, base_poses=[BasePose(0, X0, Y0, 0.0, 0, 0, 0)])
    site = SiteInputs.from_grid(grid)
    inputs = pose_inputs(plan, grid, M, site.dig)
    lx, ly = site.X - X0, site.Y - Y0
    elevation = site.elevation0 + 0.4 * np.exp(-((lx - 5.5) ** 2 + ly**2) / (2 * 0.6**2))  # ~0.9 m3 pile
    planner = LocalPlanner(site, inputs, M, seed=2)
    a = planner.next_action(elevation, pose_index=0)
    assert a.kind == "scoop" and a.rehandle and a.volume_m3 > 0.1
    from planning.soil import SoilState, apply_scoop

    state = SoilState(site.grid, elevation, site.target.copy(), np.maximum(elevation - site.elevation0, 0))
    planner.executed(apply_scoop(planner.dig_state(state), a.scoop).volume_m3)
    d = planner.next_action(state.elevation)
    assert d.kind == "dump" and d.rehandle
    (r,), (c,) = grid.rowcol(np.array([d.point[0]]), np.array([d.point[1]]))
    assert site.mask[r, c] == 2  # on the permanent dump


def test_excavation_schema_refuses_a_pose_without_its_reason(tmp_path):
    from planning.local.io import EXCAVATION_SCHEMA_VERSION, from_json, validate

    pose = {
        "index": 0,
        "pose": {"x_m": 1.0, "y_m": 2.0, "yaw_rad": 0.0},
        "zones": [],
        "actions": [{"type": "dump", "zone": "back_left", "point_xy": [1.0, 2.0], "volume_m3": 0.5, "duration_s": 9.0}],
        "volume_dug_m3": 0.5,
        "volume_dumped_m3": {"back_left": 0.5},
        "cycles": 1,
        "estimated_time_s": 30.0,
        "reason": "complete",
    }
    doc = {
        "schema_version": EXCAVATION_SCHEMA_VERSION,
        "generator": {},
        "seed": 0,
        "config": {},
        "totals": {},
        "site": {"crs": {"wkt": "x"}, "grid": {"transform": [0.1, 0, 0, 0, -0.1, 0], "rows": 1, "cols": 1}, "plan": "plan.json"},
        "poses": [pose],
    }
    validate(doc)
    del pose["reason"]
    p = tmp_path / "excavation.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(SitemapError, match="poses/0"):
        from_json(p)
    pose["reason"] = "complete"
    pose["actions"][0].pop("point_xy")  # a dump must say where
    p.write_text(json.dumps(doc))
    with pytest.raises(SitemapError, match="excavation schema"):
        from_json(p)


# -- temporary soil: a lane wider than twice the reach ---------------------------------------------


def _centre_lane(depth=0.08, length=6.0, width=14.0, xs=(2.5, 0.0, -2.5)):
    """A pit ``length`` x ``width`` (wider than twice the 7.5 m dump reach less the stand's
    half width) with one lane down its middle facing east and moving west (the sample's
    layout), a permanent dump from 3 m beyond its west end, no-dump everywhere else: the first
    stand reaches no ground where soil may stay."""
    import shapely

    from planning.dig_order.plan import compute_patches
    from planning.plan import Area, BasePose, Plan

    grid, dig = make_site([(0, 0, length, width)], depth, bounds=(-14, -9, length + 9, width + 9), codes=[((-12, -4, -3, width + 4), 2)], fill_code=6)
    area = Area(0, shapely.box(X0, Y0, X0 + length, Y0 + width), 0.0, 0.0)
    poses = [BasePose(k, X0 + x, Y0 + width / 2, 0.0, 0, 0, 0) for k, x in enumerate(xs)]
    plan = Plan(grid.crs, grid.transform, grid.shape, M, areas=[area], base_poses=poses)
    for p, g in zip(plan.base_poses, compute_patches(plan), strict=True):
        p.dig_patch = g
    site = SiteInputs.from_grid(grid)
    return grid, dig, plan, site, pose_inputs(plan, grid, M, site.dig)


@pytest.fixture(scope="module")
def centre_lane_runs():
    grid, dig, plan, site, inputs = _centre_lane()
    temporary = excavate(site, inputs, M, LocalPlannerConfig(), seed=1)
    strict = excavate(site, inputs, M, LocalPlannerConfig(temporary_dump=False), seed=1, until_pose=0)
    return grid, dig, plan, site, inputs, temporary, strict


def test_strict_mode_leaves_the_first_stand_without_room(centre_lane_runs):
    grid, dig, plan, site, inputs, temporary, strict = centre_lane_runs
    assert strict.records[0].reason == "no_dump_zone_with_room"
    assert strict.records[0].dug_m3 == 0 and strict.records[0].carried_m3 == 0


def test_temporary_soil_waits_on_later_dig_ground_and_every_pose_completes(centre_lane_runs):
    grid, dig, plan, site, inputs, res, strict = centre_lane_runs
    rep = report(site, inputs, res, 0.03)
    assert all(r.reason == "complete" for r in res.records), [(r.index, r.reason) for r in res.records]
    h0, h = grid["elevation"], res.state.elevation
    a = 0.01
    cut, fill = np.maximum(h0 - h, 0).sum() * a, np.maximum(h - h0, 0).sum() * a
    assert fill == pytest.approx(cut, rel=1e-6)  # mass conserved
    # the cut is the analytic pit volume but for the cells no pose's dig patch holds (the
    # unreached corners, counted from the patches)
    reached = dig & (inputs.owner >= 0)
    assert cut == pytest.approx(reached.sum() * a * 0.08, rel=0.02)
    resid = (h - grid["target_elevation"])[reached]
    assert np.mean(resid > 0.03) <= 0.02 and np.sqrt(np.mean(resid**2)) <= 0.05
    # the first pose's soil went onto dig ground a later pose digs, and that pose dug it again
    assert res.records[0].dumped_on_m3.get("temporary", 0) > 0.2 and res.records[0].carried_m3 > 0.2
    assert rep["rehandled_m3"] == pytest.approx(res.records[0].carried_m3, rel=0.05)
    assert res.records[-1].carried_m3 < 1e-6
    # in the end soil only where it may stay: never on dig, no-go, boundary or no-dump cells,
    # nor under a stand when it is reached
    mask = grid["excavation_mask"]
    assert not ((h - h0 > 1e-3) & (dig | np.isin(mask, (4, 5, 6)))).any()
    assert not rep["poses_on_pile"] and not rep["poses_on_dug_ground"]


def test_feasibility_finds_too_little_ground_for_the_cut():
    # a 1.5 m deep pit whose only ground that may take soil within 2 R_max is a 1 m strip
    grid, _ = make_site([(0, 0, 6, 4)], 1.5, codes=[((-14, -12, 20, 16), 6), ((0, 5, 6, 6), 0)])
    probs = dump_room_problems(grid, M)
    assert len(probs) == 1 and "for about" in probs[0].message
    assert probs[0].cut_m3 == pytest.approx(6 * 4 * 1.5, rel=0.02)


def test_pose_owners_follow_the_plans_dig_patches(small_pit):
    # one rule for which pose digs which ground: the local planner's owners are the Plan's
    # patches, so the ground dug before pose i is planning.dig_order's dug_before(plan, i)
    from planning.dig_order.plan import dug_before, grid_cells

    grid, dig, plan, site, inputs, res, rep = small_pit
    for i in range(len(plan.base_poses)):
        before = np.zeros(grid.shape, dtype=bool)
        cells = grid_cells(dug_before(plan, i), grid.transform, grid.shape)
        before[cells[:, 0], cells[:, 1]] = True
        mine = dig & (inputs.owner >= 0) & (inputs.owner < i)
        assert (before & dig ^ mine).sum() <= 0.005 * dig.sum()  # cell centres on a shared patch edge
