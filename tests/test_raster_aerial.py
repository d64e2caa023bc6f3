"""rasterize on real aerial tiles (laspy's test data): CRS records, units, and the
ground band against the tiles' own class-2 (ground) points."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import laspy
import numpy as np
import pytest
import rasterio

from sitemap.raster.config import RasterConfig
from sitemap.raster.rasterize import BANDS, rasterize
from sitemap.raster.reproject import Reprojector
from sitemap.raster.source import open_cloud

DATA = Path(__file__).parent / "data" / "aerial"
FT, FTUS = 0.3048, 1200.0 / 3937.0


def class2_vs_ground(path: Path, res: float, **kw):
    """(result, |ground - z| at class-2 points (CRS units), class-2 noise (CRS units), fraction covered)."""
    result = rasterize(path, RasterConfig(resolution=res, **kw), workers=2)
    g = result.grid
    las = laspy.read(path)
    m = las.classification == 2
    x, y, z = np.asarray(las.x)[m], np.asarray(las.y)[m], np.asarray(las.z)[m]
    src = open_cloud(path)
    x, y, z = Reprojector(src.crs, g.crs if "crs" not in kw else src.crs.__class__.from_user_input(kw["crs"]))(x, y, z)
    r, c = g.rowcol(x, y)
    inside = (r >= 0) & (r < g.shape[0]) & (c >= 0) & (c < g.shape[1])
    d = g["ground"][r[inside], c[inside]] - z[inside]
    ok = np.isfinite(d)
    # Noise of the ground points themselves: spread of class-2 heights sharing a cell.
    key = r[inside] * g.shape[1] + c[inside]
    order = np.lexsort((z[inside], key))
    ks, zs = key[order], z[inside][order]
    same = ks[1:] == ks[:-1]
    noise = float(np.median(np.abs(np.diff(zs)[same]))) if same.any() else float("nan")
    return result, np.abs(d[ok]), noise, float(ok.mean())


@pytest.mark.parametrize(
    "name, res, file_unit, metres_per_unit, epsg, kw",
    [
        ("autzen_trim.laz", 1.0, "foot", FT, 32610, {}),  # Oregon Lambert in feet -> UTM 10N metres
        # projected in metres: kept. 1 point in 20 m² (0.05 a 1 m cell, at the sparse limit)
        ("append-bug.laz", 1.0, "metre", 1.0, 2154, {"min_points_per_cell": 0.02}),
        ("file_with_both_wkt_and_geotiff_vlrs.las", 0.1, "US survey foot", FTUS, 32614, {}),  # Nebraska ftUS -> UTM 14N
    ],
)
def test_tile_in_metres_and_ground(name, res, file_unit, metres_per_unit, epsg, kw):
    """The grid is always metres: a tile in feet goes to its UTM zone and its heights to metres."""
    result, d, noise, covered = class2_vs_ground(DATA / name, res, **kw)
    g, rep = result.grid, result.report
    assert rep["crs"]["units"]["horizontal"] == "metre" and rep["crs"]["units"]["vertical"] == "metre"
    assert g.crs.to_epsg() == epsg
    assert rep["crs"]["reprojected"] is (metres_per_unit != 1.0)
    assert g.resolution == pytest.approx(res)
    assert g.tags["height_units"] == "metre"
    # No vertical CRS in these files: heights keep their datum, reported as unknown.
    assert g.tags["vertical_datum"] == "unknown" and file_unit in rep["crs"]["vertical"]["source"]
    # Heights in metres: the ground band spans the class-2 heights times the unit.
    las = laspy.read(DATA / name)
    z2 = np.asarray(las.z)[las.classification == 2] * metres_per_unit
    # (percentiles, not min/max: append-bug.laz has below-ground noise streaks, class 65,
    # in cells outside the ground points' coverage)
    gnd = g["ground"][np.isfinite(g["ground"])]
    assert np.percentile(z2, 0.5) - 1.0 < np.percentile(gnd, 1) < np.median(z2) < np.percentile(gnd, 99)
    assert np.nanmedian(g["ground"]) == pytest.approx(np.median(z2), abs=10.0)
    med = float(np.median(d))
    print(f"{name}: median |ground - class2| {med * 100:.1f} cm, class-2 noise {noise:.3f} m, covered {covered:.3f}")
    assert covered > 0.95
    # Within the ground points' own noise (floor: 2 cm, two steps of append-bug.laz's 1 cm z
    # quantum; a median over interpolated cells lands a hair above it, hence the 0.1 %).
    assert med <= max(noise, 0.02) * 1.001
    assert np.percentile(d, 75) < 0.15


def test_both_records_wkt_wins_and_disagreement_reported():
    src = open_cloud(DATA / "file_with_both_wkt_and_geotiff_vlrs.las")
    assert src.crs.to_epsg() == 6880 and src.crs_record == "wkt"
    assert any("geotiff" in n and "wkt" in n for n in src.notes)


def test_feet_reprojected_to_utm_metres():
    result, d, noise, covered = class2_vs_ground(DATA / "autzen_trim.laz", 1.0, crs="EPSG:32610")
    rep = result.report
    assert result.grid.crs.to_epsg() == 32610
    assert rep["crs"]["reprojected"] is True and rep["crs"]["units"]["horizontal"] == "metre"
    assert result.grid.resolution == pytest.approx(1.0)
    las = laspy.read(DATA / "autzen_trim.laz")
    z_ft = np.asarray(las.z)[las.classification == 2]
    gnd = result.grid["ground"]
    assert np.nanmedian(gnd) == pytest.approx(np.median(z_ft) * FT, abs=3.0)  # feet became metres
    assert float(np.median(d)) < 0.02


def test_no_crs_needs_crs_option(tmp_path):
    from sitemap.errors import SitemapError

    with pytest.raises(SitemapError, match="no CRS record.*set crs") as e:
        rasterize(DATA / "simple.las", RasterConfig(resolution=5.0))
    assert e.value.param == "crs"
    # simple.las is an Autzen subset: with the CRS given it grids in it.
    wkt = open_cloud(DATA / "autzen_trim.laz").crs.to_wkt()
    r = rasterize(DATA / "simple.las", RasterConfig(resolution="auto", crs=wkt))
    assert r.report["source_crs"]["record"].startswith("none")
    assert r.report["crs"]["units"]["horizontal"] == "metre" and r.grid.crs.to_epsg() == 32610  # feet -> UTM


def test_cli_geotiff_bands_crs_and_gdalinfo(tmp_path):
    from typer.testing import CliRunner

    from pipelines.cli import app

    site = tmp_path / "site"
    res = CliRunner().invoke(app, ["rasterize", str(DATA / "append-bug.laz"), "--site", str(site), "--resolution", "2", "--quiet"])
    assert res.exit_code == 0, res.output
    tif = site / "terrain.tif"
    with rasterio.open(tif) as ds:
        assert ds.crs.to_epsg() == 2154
        assert ds.descriptions == BANDS
        assert ds.profile["tiled"] and ds.profile["compress"] == "deflate"
        assert np.isnan(ds.nodata)
    rep = json.loads((site / "rasterize_report.json").read_text())
    for key in ("extent", "crs", "cells", "coverage", "unfilled_gaps", "height_range", "timings", "chunks", "workers"):
        assert key in rep
    assert (site / "terrain.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    if shutil.which("gdalinfo"):
        out = subprocess.run(["gdalinfo", str(tif)], capture_output=True, text=True, check=True).stdout
        assert "Lambert-93" in out
        for band in BANDS:
            assert f"Description = {band}" in out
