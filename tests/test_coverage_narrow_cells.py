"""Cells too narrow for the machine's footprint (passages between buildings).

Such a cell gets no lanes of its own: the stands of neighbouring cells dig what they
reach of it, no stand stands on it once dug, and the plan's warnings name it with the
area left undug. A dig area where nothing fits at all stays infeasible.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from pyproj import CRS
from shapely.geometry import box

from planning.bench.datasets import BenchSite, build_sites, read_footprints
from planning.bench.metrics import evaluate
from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.planner import plan_areas
from planning.workspace import footprint_polygon, points_in_dig_zones
from sitemap.machine import MachineProfile

M = MachineProfile()
DATA = Path(__file__).resolve().parents[1] / "data" / "benchmarks"


def test_narrow_passages_of_exterior_crops_window_52_do_not_make_the_area_infeasible():
    """A 60 m cut of Exterior Crops window 52: gaps between buildings 2-3 m wide (the
    footprint with margin is 3.6 m) made every orientation infeasible."""
    fp = read_footprints(DATA / "zurich_buildings_all.geojson")
    win = read_footprints(DATA / "zurich_crops_dev.geojson")
    k = win.ids.index("52")
    win.ids, win.polygons = [win.ids[k]], [win.polygons[k]]
    (full,) = build_sites("exterior-crops", fp, win)
    cut = box(465635.0, 5246155.0, 465695.0, 5246215.0)
    site = BenchSite(
        "52-cut", "exterior-crops", full.crs, full.dig.intersection(cut), full.obstacles, full.map_extent.intersection(cut.buffer(10, join_style=2))
    )
    plan = plan_areas(site.dig, M, PlannerConfig(), obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs)
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    m = evaluate(site, poses, M)
    assert m.success, m.reasons
    assert m.n_collisions == 0 and m.n_off_map == 0 and m.n_on_dug == 0
    for p in plan.base_poses:
        assert not footprint_polygon(M, p.x, p.y, p.yaw, margin=True).intersects(site.obstacles)

    narrow = [c for c in plan.cells if c.visit_order < 0]
    assert narrow, "the passages are cells of their own"
    assert not {ln.cell_id for ln in plan.lanes} & {c.id for c in narrow}  # no lanes of their own
    sample = 0.25
    for c in narrow:
        # Too narrow: no footprint with margin fits in the cell's inscribed circle.
        assert shapely.maximum_inscribed_circle(c.polygon).length * 2 < 2 * M.footprint.width
        w = [w for w in plan.warnings if re.search(rf"area {c.area_id}, cell {c.id} \(", w)]
        assert len(w) == 1, plan.warnings
        reported = float(re.search(r"([0-9.]+) m² of it is out of every stand's reach", w[0]).group(1))
        # The reported undug area, by brute force over the cell's ground.
        x0, y0, x1, y1 = c.polygon.bounds
        gx, gy = np.meshgrid(np.arange(x0 + sample / 2, x1, sample), np.arange(y0 + sample / 2, y1, sample))
        inside = shapely.contains_xy(c.polygon, gx, gy)
        px, py = gx[inside], gy[inside]
        reached = np.zeros(len(px), dtype=bool)
        for p in plan.base_poses:
            reached |= points_in_dig_zones(M, p.x, p.y, p.yaw, px, py)
        assert reported == pytest.approx((~reached).sum() * sample * sample, abs=0.2)
    # Honest accounting: the undug ground of the passages is not covered.
    assert m.coverage_strict < 1.0


def test_a_dig_area_where_nothing_fits_is_still_infeasible():
    """A 2.5 m gap between two buildings, alone: no stand fits anywhere."""
    x0, y0 = 465_000.0, 5_247_000.0
    gap = box(x0, y0, x0 + 2.5, y0 + 30)
    walls = box(x0 - 20, y0 - 5, x0, y0 + 35).union(box(x0 + 2.5, y0 - 5, x0 + 22.5, y0 + 35))
    with pytest.raises(PlanningInfeasible) as e:
        plan_areas(gap, M, PlannerConfig(), obstacles=walls, crs=CRS.from_epsg(32632))
    assert e.value.constraint == "collision"


def test_an_area_where_nothing_fits_beside_a_plannable_one_is_reported_not_fatal():
    """A 2.5 m gap between buildings, cut off from the pit: the pit is planned, the gap
    is kept as an area without cells and reported with its undug area."""
    x0, y0 = 465_000.0, 5_247_000.0
    gap = box(x0, y0, x0 + 2.5, y0 + 30)
    walls = box(x0 - 20, y0 - 5, x0, y0 + 35).union(box(x0 + 2.5, y0 - 5, x0 + 22.5, y0 + 35))
    pit = box(x0 + 40, y0, x0 + 60, y0 + 15)
    plan = plan_areas(gap.union(pit), M, PlannerConfig(), obstacles=walls, crs=CRS.from_epsg(32632))
    assert len(plan.areas) == 2 and plan.base_poses
    lost = [a for a in plan.areas if not a.cell_ids]
    assert len(lost) == 1 and lost[0].polygon.equals(gap)
    (w,) = [w for w in plan.warnings if w.startswith(f"area {lost[0].id} (")]
    assert "75.0 m² of it is out of every stand's reach" in w  # the pit's stands are > 17 m away
    for p in plan.base_poses:
        assert not footprint_polygon(M, p.x, p.y, p.yaw, margin=True).intersects(walls)
    # Honest coverage: the gap's 75 m² of the 375 m² are not covered.
    assert plan.metrics.coverage == pytest.approx(300 / 375, abs=0.01)
