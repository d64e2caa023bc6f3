"""rasterize and layers on heights of any datum and unit: a compound CRS in US survey feet
with geoid (EGM96) heights gives the terrain of the same points in UTM + ellipsoidal metres;
a datum whose grid is missing (NAVD88 here) is refused; cut volumes are cubic metres.

Truth: the points are generated in UTM 15N with WGS84 ellipsoidal heights on a known plane,
and transformed with pyproj (PROJ with Debian proj-data's egm96_15.gtx, network off) to
NAD83 / Illinois West (ftUS) + EGM96 height in US survey feet. proj-data ships no NAVD88
geoid (g2012/g2018) grid, so the converted tile uses EGM96 heights in feet; the NAVD88 tile
checks the refusal. Seed 17.
"""

from __future__ import annotations

import json
from pathlib import Path

import laspy
import numpy as np
import pyproj
import pytest
from pyproj import CRS, Transformer
from typer.testing import CliRunner

from pipelines.cli import app
from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid
from sitemap.raster.config import RasterConfig
from sitemap.raster.crs import compound, vertical_in_unit
from sitemap.raster.rasterize import rasterize
from sitemap.raster.reproject import use_system_proj_data, vertical_operation

SEED = 17
FTUS = 1200.0 / 3937.0
LON0, LAT0 = -90.1, 38.6  # Illinois, UTM zone 15N; EGM96 N is about -32 m here
UTM = CRS.from_epsg(32615)
SIDE, SPACING, RES = 30.0, 0.25, 0.5
SLOPE = (0.02, 0.01)  # the plane's gradient (m/m, east and north)
H0 = 120.0  # ellipsoidal height (m) at the south-west corner


def _origin() -> tuple[float, float]:
    e, n = Transformer.from_crs("EPSG:4326", UTM, always_xy=True).transform(LON0, LAT0)
    return float(np.floor(e)), float(np.floor(n))


def plane(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    e0, n0 = _origin()
    return H0 + SLOPE[0] * (x - e0) + SLOPE[1] * (y - n0)


def points() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jittered grid over the square, UTM 15N metres, ellipsoidal heights on the plane."""
    rng = np.random.default_rng(SEED)
    e0, n0 = _origin()
    g = np.arange(SPACING / 2, SIDE, SPACING)
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    x = e0 + x + rng.uniform(-0.4, 0.4, x.size) * SPACING
    y = n0 + y + rng.uniform(-0.4, 0.4, y.size) * SPACING
    return x, y, plane(x, y)


def write_las(path: Path, crs: CRS, x: np.ndarray, y: np.ndarray, z: np.ndarray, scale: float) -> Path:
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.offsets = [float(np.floor(x.min())), float(np.floor(y.min())), float(np.floor(z.min()))]
    header.scales = [scale] * 3
    header.add_crs(crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.write(path)
    return path


def feet_crs() -> CRS:
    """NAD83 / Illinois West (ftUS) + EGM96 height in US survey feet (no EPSG code: built)."""
    return compound(CRS.from_epsg(3436), vertical_in_unit(CRS.from_epsg(5773), "US survey foot", FTUS))


@pytest.fixture(scope="module")
def tiles(tmp_path_factory) -> dict[str, Path]:
    assert not pyproj.network.is_network_enabled()  # grids only from proj-data, none downloaded
    use_system_proj_data()
    d = tmp_path_factory.mktemp("datum")
    x, y, h = points()
    truth = write_las(d / "utm_ellipsoidal.las", UTM.to_3d(), x, y, h, 1e-4)
    _, t = vertical_operation(UTM.to_3d(), feet_crs())
    assert any("egm96" in g.short_name.lower() for op in t.operations for g in op.grids)  # a real geoid, not the ballpark
    X, Y, H = t.transform(x, y, h)
    feet = write_las(d / "illinois_ftus_egm96.las", feet_crs(), np.asarray(X), np.asarray(Y), np.asarray(H), 1e-3)
    navd = write_las(d / "illinois_ftus_navd88.las", CRS("EPSG:3436+6360"), np.asarray(X), np.asarray(Y), np.asarray(H), 1e-3)
    return {"truth": truth, "feet": feet, "navd88": navd, "H_ft": np.asarray(H), "h": h}


def test_compound_feet_geoid_tile_equals_utm_ellipsoidal_tile(tiles):
    # The file's heights really are geoid heights in feet: about (h - N) / 0.3048 m, N ~ -32 m.
    assert np.median(tiles["h"] - tiles["H_ft"] * FTUS) == pytest.approx(-31.7, abs=1.5)
    ref = rasterize(tiles["truth"], RasterConfig(resolution=RES), workers=1)
    got = rasterize(tiles["feet"], RasterConfig(resolution=RES), workers=1)
    g, r = got.grid, ref.grid
    assert g.crs.to_epsg() == 32615  # a feet CRS goes to its UTM zone
    assert "UTM zone" in got.report["crs"]["chosen_by"]
    assert g.tags["vertical_datum"] == "WGS84 ellipsoidal" and r.tags["vertical_datum"] == "WGS84 ellipsoidal"
    assert "EGM96" in got.report["crs"]["vertical"]["source"]
    assert any("egm96" in name.lower() for name in got.report["crs"]["vertical"]["grids"])
    assert g.units["elevation"] == "m"
    # Same cells (snapped origins), same heights to 1 cm.
    assert g.resolution == r.resolution == RES
    dc = round((g.transform.c - r.transform.c) / RES)
    dr = round((r.transform.f - g.transform.f) / RES)
    rows, cols = min(g.shape[0], r.shape[0] - dr), min(g.shape[1], r.shape[1] - dc)
    assert rows > 50 and cols > 50
    for band in ("elevation", "ground"):
        a = g[band][:rows, :cols]
        b = r[band][dr : dr + rows, dc : dc + cols]
        both = np.isfinite(a) & np.isfinite(b)
        assert both.mean() > 0.95
        assert np.max(np.abs(a[both] - b[both])) < 0.01, band
    # And both are the plane (ellipsoidal metres) at the cell centres, to the sampling error.
    rr, cc = np.nonzero(np.isfinite(g["elevation"]))
    x, y = g.xy(rr, cc)
    assert np.median(np.abs(g["elevation"][rr, cc] - plane(x, y))) < 0.005


def test_navd88_without_its_grid_is_refused_naming_datum_and_option(tiles, tmp_path):
    with pytest.raises(SitemapError) as e:
        rasterize(tiles["navd88"], RasterConfig(resolution=RES))
    assert e.value.param == "vertical_crs" and "NAVD88 height (ftUS)" in str(e.value) and "--" not in e.value.problem
    res = CliRunner().invoke(app, ["rasterize", str(tiles["navd88"]), "--site", str(tmp_path / "s"), "--quiet"])
    assert res.exit_code == 2
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "NAVD88 height (ftUS)" in err and "--vertical-crs" in err
    assert not (tmp_path / "s" / "terrain.tif").exists()


def test_vertical_crs_option_overrides_a_file_without_one(tmp_path):
    """A UTM file without a vertical CRS: heights of unknown datum unless --vertical-crs says."""
    x, y, h = points()
    f = write_las(tmp_path / "utm2d.las", UTM, x, y, h, 1e-4)
    unknown = rasterize(f, RasterConfig(resolution=RES))
    assert unknown.grid.tags["vertical_datum"] == "unknown"
    ell = rasterize(f, RasterConfig(resolution=RES, vertical_crs="ellipsoidal"))
    assert ell.grid.tags["vertical_datum"] == "WGS84 ellipsoidal"
    np.testing.assert_array_equal(ell.grid["elevation"], unknown.grid["elevation"])
    # Declared EGM96 (metres): converted by h = H + N, N ~ -32 m here.
    egm = rasterize(f, RasterConfig(resolution=RES, vertical_crs="EPSG:5773"))
    d = egm.grid["elevation"] - unknown.grid["elevation"]
    assert np.nanmedian(d) == pytest.approx(-31.7, abs=1.5) and np.nanmax(d) - np.nanmin(d) < 0.05


def _design(path: Path, grid: SiteGrid, name: str, box: tuple[float, float, float, float]) -> Path:
    to_ll = Transformer.from_crs(grid.crs, "EPSG:4326", always_xy=True)
    x0, y0, x1, y1 = box
    ring = [list(to_ll.transform(x, y)) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))]
    fc = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"name": name}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}
    path.write_text(json.dumps(fc))
    return path


def test_cut_volume_in_cubic_metres_from_a_feet_tile(tiles, tmp_path):
    site = tmp_path / "site"
    r = CliRunner().invoke(app, ["rasterize", str(tiles["feet"]), "--site", str(site), "--resolution", str(RES), "-j", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    terrain = SiteGrid.read(site / "terrain.tif")
    assert terrain.tags["vertical_datum"] == "WGS84 ellipsoidal" and terrain.tags["height_units"] == "metre"
    # A 10 m x 10 m square on cell edges in the middle of the tile.
    e0, n0 = _origin()
    x0 = np.ceil((e0 + 10.0) / RES) * RES
    y0 = np.ceil((n0 + 10.0) / RES) * RES
    box = (x0, y0, x0 + 10.0, y0 + 10.0)
    # depth=1 m: 100 m² x 1 m = 100 m³ (a foot would give 30.5).
    d = _design(tmp_path / "depth.geojson", terrain, "dig depth=1", box)
    r = CliRunner().invoke(app, ["layers", str(d), "--site", str(site), "--quiet"])
    assert r.exit_code == 0, r.output
    rep = json.loads((site / "layers_report.json").read_text())
    assert rep["dig"][0]["cut_volume_m3"] == pytest.approx(100.0, abs=0.05)
    assert SiteGrid.read(site / "site.tif").tags["vertical_datum"] == "WGS84 ellipsoidal"
    # elevation= (EGM96 metres) 2 m below the plane's MSL height at the square's centre: the
    # volume is the plane's mean height above the target, h - (H_target + N), over 100 m².
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    lon, lat = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True).transform(cx, cy)
    _, t = vertical_operation(CRS("EPSG:4326+5773"), CRS.from_epsg(4979))
    n = float(t.transform(lon, lat, 0.0)[2])  # EGM96 undulation at the centre
    target_msl = float(plane(np.array(cx), np.array(cy))) - n - 2.0
    d = _design(tmp_path / "elev.geojson", terrain, f"dig elevation={target_msl:.3f}", box)
    r = CliRunner().invoke(app, ["layers", str(d), "--site", str(site), "--elevation-datum", "egm96", "--quiet"])
    assert r.exit_code == 0, r.output
    rep = json.loads((site / "layers_report.json").read_text())
    # N varies by well under a millimetre over 10 m; the plane's mean over the square is its centre value.
    assert rep["dig"][0]["cut_volume_m3"] == pytest.approx(100.0 * (2.0 + (target_msl - round(target_msl, 3))), abs=0.1)


def test_absolute_target_on_unknown_datum_terrain_is_refused(tmp_path):
    x, y, h = points()
    f = write_las(tmp_path / "utm2d.las", UTM, x, y, h, 1e-4)
    site = tmp_path / "site"
    assert CliRunner().invoke(app, ["rasterize", str(f), "--site", str(site), "--resolution", str(RES), "-j", "1", "--quiet"]).exit_code == 0
    terrain = SiteGrid.read(site / "terrain.tif")
    e0, n0 = _origin()
    d = _design(tmp_path / "elev.geojson", terrain, "dig elevation=150", (e0 + 10, n0 + 10, e0 + 20, n0 + 20))
    r = CliRunner().invoke(app, ["layers", str(d), "--site", str(site), "--elevation-datum", "egm96", "--quiet"])
    assert r.exit_code == 2
    assert "unknown datum" in r.stderr and "--vertical-crs" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    d = _design(tmp_path / "depth.geojson", terrain, "dig depth=1", (e0 + 10, n0 + 10, e0 + 20, n0 + 20))
    assert CliRunner().invoke(app, ["layers", str(d), "--site", str(site), "--quiet"]).exit_code == 0  # depths need no datum


def _geotiff_las(path: Path, x, y, z, keys: list[tuple[int, int]]) -> Path:
    """LAS 1.2 with only a GeoTIFF GeoKeyDirectory VLR holding ``keys`` (id, value)."""
    from laspy.vlrs.known import GeoKeyDirectoryVlr, GeoKeyEntryStruct

    vlr = GeoKeyDirectoryVlr()
    entries = []
    for key_id, value in [(1024, 1), *keys]:  # GTModelTypeGeoKey = projected
        e = GeoKeyEntryStruct()
        e.id, e.tiff_tag_location, e.count, e.value_offset = key_id, 0, 1, value
        entries.append(e)
    vlr.geo_keys = entries
    vlr.geo_keys_header.number_of_keys = len(entries)
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets = [float(np.floor(np.min(x))), float(np.floor(np.min(y))), float(np.floor(np.min(z)))]
    header.scales = [1e-3] * 3
    header.vlrs.append(vlr)
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.write(path)
    return path


def test_geotiff_vertical_keys_give_the_same_terrain(tiles, tmp_path):
    """ProjectedCSTypeGeoKey 3436 + VerticalCSTypeGeoKey 5773 (EGM96) + VerticalUnitsGeoKey 9003
    (US survey foot): keys laspy does not read, and the same heights as the WKT compound tile."""
    las = laspy.read(tiles["feet"])
    f = _geotiff_las(tmp_path / "geokeys.las", np.asarray(las.x), np.asarray(las.y), np.asarray(las.z), [(3072, 3436), (4096, 5773), (4099, 9003)])
    from sitemap.raster.source import open_cloud

    src = open_cloud(f)
    assert src.crs.is_compound and src.crs_record == "geotiff" and src.z_unit == ("US survey foot", FTUS)
    got = rasterize(f, RasterConfig(resolution=RES), workers=1)
    ref = rasterize(tiles["feet"], RasterConfig(resolution=RES), workers=1)
    assert got.grid.tags["vertical_datum"] == "WGS84 ellipsoidal"
    assert got.grid.transform == ref.grid.transform and got.grid.shape == ref.grid.shape
    d = got.grid["elevation"] - ref.grid["elevation"]
    assert np.nanmax(np.abs(d)) < 0.01
    # Units only (no vertical CS): heights in feet, datum unknown, converted to metres.
    f2 = _geotiff_las(tmp_path / "units_only.las", np.asarray(las.x), np.asarray(las.y), np.asarray(las.z), [(3072, 3436), (4099, 9003)])
    unk = rasterize(f2, RasterConfig(resolution=RES), workers=1)
    assert unk.grid.tags["vertical_datum"] == "unknown"
    assert np.nanmedian(unk.grid["elevation"]) == pytest.approx(np.median(tiles["H_ft"]) * FTUS, abs=0.05)
