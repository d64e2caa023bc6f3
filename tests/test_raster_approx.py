"""The approximate ECEF -> UTM transform (sitemap.raster.approx) against pyproj's exact one.

A real site far from its zone's central meridian: Geneva (46.20 N, 6.14 E) lies in UTM
zone 32 (central meridian 9 E), 2.9 deg west of it, where the Transverse Mercator is
most curved within the zone; a 1.2 km x 1.2 km patch, heights 370-470 m.
"""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import CRS, Transformer

from sitemap.raster.reproject import Reprojector

LAT, LON = 46.2044, 6.1432  # Geneva
TOL = 1e-4  # m: the default bound, 1/10 of the LAS millimetre


@pytest.fixture(scope="module")
def site():
    rng = np.random.default_rng(7)
    n = 400_000
    lat = LAT + rng.uniform(-0.0055, 0.0055, n)
    lon = LON + rng.uniform(-0.008, 0.008, n)
    h = rng.uniform(370.0, 470.0, n)
    X, Y, Z = Transformer.from_crs(CRS.from_epsg(4979), CRS.from_epsg(4978), always_xy=True).transform(lon, lat, h)
    grid = CRS.from_epsg(32632)
    exact = Transformer.from_crs(CRS.from_epsg(4978), grid.to_3d(), always_xy=True).transform(X, Y, Z)
    return np.asarray(X), np.asarray(Y), np.asarray(Z), grid, [np.asarray(v) for v in exact]


def _approx(grid, X, Y, Z, tol=TOL, chunks=1):
    rp = Reprojector(CRS.from_epsg(4978), grid, tol)
    assert rp.approximate
    out = [np.empty_like(X), np.empty_like(Y), np.empty_like(Z)]
    for sl in np.array_split(np.arange(X.size), chunks):
        x, y, z = X[sl].copy(), Y[sl].copy(), Z[sl].copy()
        rp.in_place(x, y, z)
        out[0][sl], out[1][sl], out[2][sl] = x, y, z
    return out, rp.approx_stats()


def test_zone_is_far_from_central_meridian(site):
    *_, grid, exact = site
    assert grid.to_epsg() == 32632
    assert abs(LON - 9.0) > 2.8
    assert np.abs(exact[0] - 500_000).max() > 210_000  # easting 220 km west of the meridian


def test_approximation_within_bound_of_pyproj(site):
    X, Y, Z, grid, exact = site
    (x, y, z), st = _approx(grid, X, Y, Z)
    err = max(float(np.abs(a - b).max()) for a, b in zip((x, y, z), exact))
    print(f"max |approx - pyproj| {err * 1e6:.1f} um over {X.size} points, {st.cubes} cubes, {st.cubes_failed} fell back")
    assert st.exact_points == 0 and st.cubes_failed == 0  # the bound holds everywhere on this site: no fallback needed
    assert err <= TOL
    # The check points see the worst case: the largest error of any point is within
    # the largest error measured at a cube centre (the interpolation error peaks there).
    assert err <= st.max_check_error * 1.01 + 1e-9
    # And it is far below the LAS 1 mm scale (16 m cubes: ~10 um).
    assert err < 2e-5


def test_fallback_is_exact_and_chunking_does_not_matter(site):
    X, Y, Z, grid, exact = site
    # A bound below the interpolation error: every cube fails its check, every point goes exact.
    (x, y, z), st = _approx(grid, X, Y, Z, tol=1e-7)
    assert st.cubes_failed == st.cubes > 0 and st.exact_points == X.size
    for a, b in zip((x, y, z), exact):
        np.testing.assert_array_equal(a, b)
    # The lattice is absolute: 1 chunk and 7 chunks give the same bits.
    one, _ = _approx(grid, X, Y, Z, chunks=1)
    seven, _ = _approx(grid, X, Y, Z, chunks=7)
    for a, b in zip(one, seven):
        np.testing.assert_array_equal(a, b)


def test_non_finite_points_stay_non_finite():
    grid = CRS.from_epsg(32632)
    X, Y, Z = Transformer.from_crs(CRS.from_epsg(4979), CRS.from_epsg(4978), always_xy=True).transform([LON, LON], [LAT, LAT], [400.0, 401.0])
    x, y, z = np.array([X[0], np.nan, X[1]]), np.array([Y[0], Y[0], Y[1]]), np.array([Z[0], Z[0], Z[1]])
    rp = Reprojector(CRS.from_epsg(4978), grid, TOL)
    rp.in_place(x, y, z)
    assert np.isfinite(x[[0, 2]]).all() and not np.isfinite(x[1])
    assert rp.approx_stats().exact_points == 1  # only the NaN point went the exact way
    assert z[2] - z[0] == pytest.approx(1.0, abs=1e-4)


def test_rasterize_approx_and_exact_agree(tmp_path):
    """The whole stage with the approximation and with --exact-transform: the same grid;
    the bands differ only where a point within ~10 um of a cell border changed cells
    (a sparse cloud, ~1.5 points a cell, so that single points decide cells)."""
    from test_raster_site import AnalyticSite, make_cloud, write_ecef_laz

    from sitemap.raster.config import RasterConfig
    from sitemap.raster.rasterize import rasterize

    site = AnalyticSite()
    laz = write_ecef_laz(tmp_path / "map.laz", make_cloud(site, density=150.0, seed=3), site.frame)
    a = rasterize(laz, RasterConfig())
    e = rasterize(laz, RasterConfig(transform_tolerance=0.0))
    assert a.report["crs"]["approximate_transform"]["exact_fallback_points"] == 0
    assert a.report["crs"]["approximate_transform"]["max_check_error_m"] < 2e-5
    assert e.report["crs"]["approximate_transform"] is None
    assert a.grid.transform == e.grid.transform and a.grid.shape == e.grid.shape
    # A point within 10 um of a cell border lies there with probability ~4e-4 (4 borders x
    # 1e-5 m / 0.1 m); at ~1.5 points a cell that is the rate at which cells may differ.
    for band in ("elevation", "ground", "count"):
        x, y = np.asarray(a.grid[band], float), np.asarray(e.grid[band], float)
        same_mask = np.isfinite(x) == np.isfinite(y)
        both = np.isfinite(x) & np.isfinite(y)
        differ = np.abs(x[both] - y[both]) > 1e-4
        print(f"{band}: {(~same_mask).sum()} cells known in one only, {differ.sum()} of {both.sum()} differ by > 0.1 mm")
        assert (~same_mask).mean() < 1e-3 and differ.mean() < 1e-3
