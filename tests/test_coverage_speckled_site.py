"""plan_site on a surveyed-looking site.tif: thousands of 1-cell specks of no data and
single non-traversable cells (fence posts) around and inside a dig rectangle."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import CRS
from shapely.geometry import box

from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.planner import plan_site
from planning.workspace import footprint_polygon
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile

M = MachineProfile()
UTM = CRS.from_epsg(32632)
X0, Y0 = 465_000.0, 5_247_000.0


def _speckled_site(tmp_path, speck_share: float, seed: int = 3):
    rng = np.random.default_rng(seed)
    grid = SiteGrid.from_bounds(UTM, (X0 - 30, Y0 - 25, X0 + 50, Y0 + 35), 0.1)
    X, Y = grid.cell_centers()
    lx, ly = X - X0, Y - Y0
    mask = np.zeros(grid.shape, dtype=np.float32)
    pit = (lx >= 0) & (lx <= 15.6) & (ly >= 0) & (ly <= 11.5)
    mask[pit] = 1
    mask[(lx >= 24) & (lx <= 32) & (ly >= 0) & (ly <= 11.5)] = 2  # permanent dump east of the pit
    elevation = np.full(grid.shape, 410.0, dtype=np.float32)
    traversable = np.ones(grid.shape, dtype=np.float32)
    # scan shadows: isolated cells without data everywhere, dig area included
    specks = rng.random(grid.shape) < speck_share
    elevation[specks] = np.nan
    traversable[specks] = np.nan
    # fence posts: single surveyed cells that are not traversable, a row 3 m south of the pit
    post_cols = np.arange(-5.0, 20.0, 2.0)
    posts = [(X0 + x + 0.05, Y0 - 3.0 + 0.05) for x in post_cols]
    rows, cols = grid.rowcol(np.array([p[0] for p in posts]), np.array([p[1] for p in posts]))
    elevation[rows, cols] = 410.0
    traversable[rows, cols] = 0.0
    occupancy = (~np.isfinite(elevation) | (traversable < 0.5)).astype(np.float32)
    grid["elevation"] = elevation
    grid["target_elevation"] = np.where(pit, elevation - 1.0, elevation).astype(np.float32)
    grid["excavation_mask"] = mask
    grid["occupancy"] = occupancy
    grid["traversable"] = traversable
    site = SiteGrid.read(grid.write(tmp_path / "site.tif"))
    return site, [box(x - 0.05, y - 0.05, x + 0.05, y + 0.05) for x, y in posts], int(specks.sum())


def test_speckled_site_plans_and_keeps_clear_of_one_cell_posts(tmp_path):
    site, posts, n_specks = _speckled_site(tmp_path, 0.01)
    assert n_specks > 4000  # thousands of 1-cell specks
    plan = plan_site(site, M, PlannerConfig())
    assert len(plan.areas) == 1
    assert plan.areas[0].polygon.area == pytest.approx(15.6 * 11.5, rel=0.01)  # specks are not holes
    assert plan.base_poses
    for p in plan.base_poses:
        fp = footprint_polygon(M, p.x, p.y, p.yaw, margin=True)
        assert not any(fp.intersects(post) for post in posts), (p.x - X0, p.y - Y0)
    assert plan.metrics.coverage >= 0.95


def test_unknown_ground_strict_is_infeasible_with_the_reason(tmp_path):
    site, _, _ = _speckled_site(tmp_path, 0.05)
    with pytest.raises(PlanningInfeasible) as e:
        plan_site(site, M, PlannerConfig(bridge_scan_gaps_m=0.0))
    assert e.value.constraint == "collision"
    assert "no elevation data" in e.value.message
