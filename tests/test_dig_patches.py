"""Dig patches and dug-before regions: read back from plan.json, they are what the
last-reacher rule and the exact audit say (planning.dig_order)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import shapely
from affine import Affine
from pyproj import CRS
from shapely.geometry import Polygon, box

from planning.config import PlannerConfig
from planning.coverage.planner import plan_areas
from planning.dig_order.exact import DugGroundAudit
from planning.dig_order.plan import cell_runs, cells_of_runs, dig_patches, dug_before, grid_cells, patch_of
from planning.geometry.footprint import FootprintBox
from planning.io.plan_json import from_json, to_json
from planning.workspace import points_in_dig_zones
from sitemap.machine import MachineProfile

M = MachineProfile()
E0, N0 = 500000.0, 5247000.0  # UTM 32N
RES = 0.5
GRID = Affine(RES, 0.0, E0 - 20, 0.0, -RES, N0 + 40)
SHAPE = (120, 140)
# An L-shaped pit (two legs of 14 m x 8 m) and a separate 10 m x 7 m pit east of it.
L_PIT = box(E0, N0, E0 + 14, N0 + 8).union(box(E0, N0, E0 + 8, N0 + 16))
SMALL = box(E0 + 26, N0 + 2, E0 + 36, N0 + 9)


@pytest.fixture(scope="module")
def plan():
    dig = shapely.MultiPolygon([L_PIT, SMALL])
    p = plan_areas(dig, M, PlannerConfig(), crs=CRS.from_epsg(32632), grid_transform=GRID, grid_shape=SHAPE)
    return from_json(to_json(p))  # everything below reads the plan back from plan.json


def _reversed(plan):
    """The same stands in reverse order, without patches (they are recomputed from the
    plan): many stands now stand on ground dug before them."""
    poses = [dataclasses.replace(p, index=i, dig_patch=None, dig_cells=None) for i, p in enumerate(reversed(plan.base_poses))]
    return from_json(to_json(dataclasses.replace(plan, base_poses=poses)))


def _last_reacher(plan, px, py):
    """Independent truth: per point, the last pose whose dig zones (exact sectors) reach it."""
    last = np.full(len(px), -1)
    for i, p in enumerate(plan.base_poses):
        last[points_in_dig_zones(plan.machine, p.x, p.y, p.yaw, px, py)] = i
    return last


def _dig_points(plan, step=0.2):
    dig = shapely.union_all([a.polygon for a in plan.areas])
    x0, y0, x1, y1 = dig.bounds
    gx, gy = np.meshgrid(np.arange(x0 + step / 2, x1, step), np.arange(y0 + step / 2, y1, step))
    inside = shapely.contains_xy(dig, gx, gy)
    return gx[inside], gy[inside]


def _clear_of(geoms, px, py, d=0.01):
    """Points farther than ``d`` from every boundary of ``geoms`` (membership there is unambiguous)."""
    edges = shapely.union_all([shapely.boundary(g) for g in geoms if not g.is_empty])
    return shapely.distance(edges, shapely.points(px, py)) > d


@pytest.mark.parametrize("order", ["planned", "reversed"])
def test_patches_and_dug_before_are_the_last_reacher_regions(plan, order):
    plan = plan if order == "planned" else _reversed(plan)
    px, py = _dig_points(plan)
    last = _last_reacher(plan, px, py)
    patches = dig_patches(plan)
    assert len(patches) == len(plan.base_poses)
    ok = _clear_of(patches, px, py)
    assert ok.mean() > 0.9
    for i in range(0, len(patches), max(1, len(patches) // 12)):
        inside = shapely.intersects_xy(patch_of(plan, i), px, py)
        assert np.array_equal(inside[ok], (last == i)[ok]), i
        before = shapely.intersects_xy(dug_before(plan, i), px, py)
        assert np.array_equal(before[ok], ((last >= 0) & (last < i))[ok]), i
    # The patches partition the dig ground every stand reaches: they overlap only in
    # bands thinner than a millimetre (the zone polygons bracket the arcs by their sag).
    total = sum(g.area for g in patches)
    assert total - shapely.union_all(patches).area <= 1e-3 * sum(g.length for g in patches)


@pytest.mark.parametrize("order", ["planned", "reversed"])
def test_footprint_on_dug_before_region_is_the_audit_residue(plan, order):
    plan = plan if order == "planned" else _reversed(plan)
    dig = shapely.union_all([a.polygon for a in plan.areas])
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    audit = DugGroundAudit(plan.machine, dig, shrink=0.1, tolerance=1e-3)
    residues = {r.index: r.geometry.area for r in audit.residues(poses)}
    ground = FootprintBox.of(plan.machine, margin=False, grow=-0.1).polygons(poses)
    on = {}
    for i in range(len(poses)):
        g = shapely.intersection(ground[i], dug_before(plan, i))
        if not g.is_empty and not shapely.buffer(g, -1e-3).is_empty:
            on[i] = g.area
    assert on.keys() == residues.keys()
    for i, a in residues.items():
        assert on[i] == pytest.approx(a, rel=1e-6, abs=1e-9)
    if order == "reversed":
        assert len(on) > 3  # the check is not vacuous
    else:
        assert plan.metrics.n_on_dug_ground == len(on) == 0


def test_patch_cells_are_the_grid_cells_centred_in_the_patch(plan):
    rows, cols = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    cx, cy = GRID @ (cols + 0.5, rows + 0.5)
    n = 0
    for p in plan.base_poses:
        truth = shapely.intersects_xy(p.dig_patch, cx, cy) if not p.dig_patch.is_empty else np.zeros(SHAPE, bool)
        got = np.zeros(SHAPE, bool)
        got[p.dig_cells[:, 0], p.dig_cells[:, 1]] = True
        assert np.array_equal(got, truth)
        n += len(p.dig_cells)
    dig_cells = shapely.intersects_xy(shapely.union_all([a.polygon for a in plan.areas]), cx, cy).sum()
    assert n >= 0.95 * dig_cells  # almost all dig cells are some pose's


def test_cell_runs_round_trip():
    cells = np.array([[3, 4], [3, 5], [3, 6], [3, 9], [0, 1], [7, 2], [7, 3]])
    runs = cell_runs(cells)
    assert runs == [[0, 1, 2], [3, 4, 7], [3, 9, 10], [7, 2, 4]]
    back = cells_of_runs(runs)
    assert sorted(map(tuple, back)) == sorted(map(tuple, cells))
    assert grid_cells(Polygon(), GRID, SHAPE).shape == (0, 2)


def test_schema_1_0_0_plan_still_reads_and_patches_are_computed(plan):
    doc = json.loads(to_json(plan))
    doc["schema_version"] = "1.0.0"
    for p in doc["base_poses"]:
        p.pop("dig_patch", None)
        p.pop("dig_patch_cells", None)
    old = from_json(json.dumps(doc))
    assert all(p.dig_patch is None for p in old.base_poses)
    for a, b in zip(dig_patches(old), dig_patches(plan)):
        assert a.symmetric_difference(b).area < 1e-6
    assert dug_before(old, 0).is_empty
    with pytest.raises(IndexError):
        dug_before(old, len(old.base_poses))
