"""The final audit in the plane (planning.coverage.dug_ground) against the definition on fine grids.

A stand is on dug ground when its footprint covers dig ground whose *last* reacher is
an earlier stand. The brute-force reference samples that definition on a grid; the
audit evaluates it with polygons, so it must find every stand any grid finds, and a
stand it clears must be clear on every grid.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box
from test_coverage_dig_order import on_dug_reference

from planning.config import PlannerConfig
from planning.coverage.planner import plan_areas
from planning.dig_order.exact import DugGroundAudit
from planning.geometry.zones import sector_ring as _sector
from planning.workspace import points_in_zone
from sitemap.machine import MachineProfile

M = MachineProfile()
DATA = Path(__file__).resolve().parents[1] / "data" / "benchmarks"


@pytest.mark.parametrize("zone", [z for z in M.zones if z.dig], ids=lambda z: z.name)
def test_zone_polygons_bracket_the_exact_sector(zone):
    """Earlier stands' zones are polygons containing the exact sector, later stands'
    polygons inside it: the audit can only over-report, never miss."""
    outer, inner = Polygon(_sector(zone, 360, True, 1e-6)), Polygon(_sector(zone, 360, False, 1e-6))
    assert outer.is_valid and inner.is_valid and inner.within(outer)
    rng = np.random.default_rng(3)
    r = rng.uniform(0, zone.r_max + 0.5, 200_000)
    a = rng.uniform(-math.pi, math.pi, 200_000)
    px, py = r * np.cos(a), r * np.sin(a)
    exact = points_in_zone(zone, 0.0, 0.0, 0.0, px, py)
    assert shapely.contains_xy(outer, px[exact], py[exact]).all()
    assert not shapely.contains_xy(inner, px[~exact], py[~exact]).any()
    # ... and both within a millimetre of it (chords of 360 segments a circle).
    assert outer.area - inner.area < 1e-3 * (outer.length + inner.length)


def test_audit_finds_every_stand_a_fine_grid_finds():
    area = box(0, 0, 30, 20)
    audit = DugGroundAudit(M, area, shrink=0.1)
    rng = np.random.default_rng(11)
    n_found = 0
    for _ in range(5):
        poses = np.column_stack([rng.uniform(0, 30, 12), rng.uniform(0, 20, 12), rng.uniform(-math.pi, math.pi, 12)])
        flagged = {r.index for r in audit.residues(poses)}
        grid = set(np.flatnonzero(on_dug_reference(area, poses, sample=0.1, shrink=0.1)).tolist())
        assert grid <= flagged
        n_found += len(grid)
        for r in audit.residues(poses):
            if shapely.maximum_inscribed_circle(r.geometry).length > 0.2:  # wide residues: any grid sees them
                assert r.index in grid
    assert n_found > 5  # the random sequences do stand on dug ground


def test_sliver_between_grid_points_is_found_and_closed():
    """Exterior Foundations Traversable way/276675015: 2 lane stands stood on a sliver
    (1.3 cm inscribed radius) that a stand of the opposite lane reached and no later
    stand did - invisible on the search's 0.25 m grid, found by the benchmark's 0.2 m
    raster. The audit sees it and a closing stand digs it after them."""
    from planning.bench.datasets import building_site, read_footprints
    from planning.bench.metrics import evaluate

    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    fid = "way/276675015"
    site = building_site("exterior-traversable", fid, fp.polygons[fp.ids.index(fid)])
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    assert plan.metrics.n_on_dug_ground == 0
    assert DugGroundAudit(M, site.dig, shrink=0.1).residues(poses) == []
    m = evaluate(site, poses, M)
    assert m.success, m.reasons
    assert m.coverage >= 0.99
    for sample in (0.2, 0.05):  # grids the planner never used
        assert not on_dug_reference(site.dig, poses, sample=sample, shrink=0.1).any()


def test_removal_effect_is_the_whole_sequence_verdict():
    """Dropping stands (the audit's last resort) is judged locally; its verdict must be
    the one the whole sequence gives, and a drop it clears must leave no stand on dug
    ground that was not before - on a 0.1 m grid the audit never used."""
    area = box(0, 0, 80, 24)
    audit = DugGroundAudit(M, area, shrink=0.1)
    rng = np.random.default_rng(5)
    n_clean = n_dirty = 0
    for _ in range(4):
        # Two lanes and scattered stands over a site longer than twice the reach, so
        # the local test leaves stands out.
        u = np.arange(2.0, 78.0, 2.5)
        lanes = [np.column_stack([u, np.full_like(u, v), np.full_like(u, math.pi)]) for v in (5.0, 11.0)]
        extra = np.column_stack([rng.uniform(0, 80, 8), rng.uniform(0, 24, 8), rng.uniform(-math.pi, math.pi, 8)])
        poses = np.vstack([lanes[0], extra[:4], lanes[1], extra[4:]])
        before = {r.index: r.geometry.area for r in audit.residues(poses)}
        for _ in range(6):
            lo = int(rng.integers(0, len(poses) - 3))
            drop = list(range(lo, lo + int(rng.integers(1, 4))))
            ok, change = audit.removal_effect(poses, drop)
            trial = np.delete(poses, drop, axis=0)
            after = {r.index: r.geometry.area for r in audit.residues(trial)}
            idx = np.delete(np.arange(len(poses)), drop)  # trial index -> original index
            whole_ok = all(int(idx[k]) in before and a <= before[int(idx[k])] * (1 + 1e-9) + 1e-12 for k, a in after.items())
            assert ok == whole_ok
            assert change == len(after) - len(before)
            if ok:
                n_clean += 1
                grid = np.flatnonzero(on_dug_reference(area, trial, sample=0.1, shrink=0.1))
                assert {int(idx[k]) for k in grid} <= set(before)
            else:
                n_dirty += 1
    assert n_clean and n_dirty  # both verdicts were exercised
