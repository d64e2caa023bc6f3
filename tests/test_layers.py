"""Layers: KML/KMZ/GeoJSON designs merged on a known grid, against independently computed truth.

Expected masks come from shapely point-in-polygon / distance tests on cell centres of
the truth rings (tests/data/kml/*.truth.json), projected here with pyproj, and the
documented precedence (docs/layers.md): nogo/obstacle > dig > boundary > nodump >
dump > neutral > outside, the boundary only on outside/dump/neutral cells.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import shapely
from pyproj import CRS, Transformer
from shapely.geometry import LineString, Polygon

from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid
from sitemap.layers.config import LayersConfig
from sitemap.layers.features import resolve
from sitemap.layers.geoid import egm96
from sitemap.layers.kml import parse_coordinates
from sitemap.layers.merge import merge, signed_distance
from sitemap.layers.read import read_design
from sitemap.layers.roles import Role, find_role, parse_target
from sitemap.layers.targets import ElevationTarget, SurfaceTarget

DATA = Path(__file__).parent / "data" / "kml"
UTM32 = CRS.from_epsg(32632)
E0, N0 = 466000.0, 5251000.0  # the test grid of make_fixtures.py
GROUND = 540.0  # flat ground, m ellipsoidal
CODES = {"neutral": 3, "dump": 2, "nodump": 6, "dig": 1, "nogo": 4, "obstacle": 4}


# -- helpers ------------------------------------------------------------------------
def make_grid(bounds=(E0, N0, E0 + 60.0, N0 + 40.0), res=0.1, ground=GROUND, crs=UTM32) -> SiteGrid:
    g = SiteGrid.from_bounds(crs, bounds, res)
    g["elevation"] = np.full(g.shape, ground, np.float32)
    g["ground"] = np.full(g.shape, ground, np.float32)
    g["traversable"] = np.ones(g.shape, np.float32)
    return g


def run(grid: SiteGrid, path: Path, **cfg):
    config = LayersConfig(**cfg)
    resolved = resolve(read_design(path), grid, config, lambda: egm96(config.proj_data_dir))
    return resolved, merge(grid, resolved, config)


def truth_geometries(truth: list[dict], crs: CRS, fence_width: float = 0.3):
    to_grid = Transformer.from_crs("EPSG:4326", crs, always_xy=True)

    def proj(ring):
        x, y = to_grid.transform(*np.asarray(ring, dtype=np.float64).T)
        return np.column_stack([x, y])

    out = []
    for t in truth:
        if t["kind"] == "polygon":
            out.append((t["role"], Polygon(proj(t["exterior"]), [proj(h) for h in t["holes"]])))
        else:
            out.append((t["role"], LineString(proj(t["coords"]))))
    return out


def expected_mask(grid: SiteGrid, truth: list[dict], boundary_width=0.5, fence_width=0.3):
    """(mask, ambiguous): the mask by the documented rules, and cells within 1 mm of a decision edge."""
    X, Y = grid.cell_centers()
    pts = shapely.points(X, Y)
    sets = {r: np.zeros(grid.shape, bool) for r in CODES}
    ambiguous = np.zeros(grid.shape, bool)
    digs = []
    for role, geom in truth_geometries(truth, grid.crs, fence_width):
        if geom.geom_type == "Polygon":
            sets[role] |= shapely.contains_xy(geom, X, Y)
            ambiguous |= shapely.dwithin(geom.boundary, pts, 1e-3)
            if role == "dig":
                digs.append(geom)
        else:
            sets[role] |= shapely.dwithin(geom, pts, fence_width / 2)
            ambiguous |= np.abs(shapely.distance(geom, pts) - fence_width / 2) < 1e-3
    mask = np.zeros(grid.shape, np.uint8)
    for role in ("neutral", "dump", "nodump"):
        mask[sets[role]] = CODES[role]
    if digs:
        union = shapely.union_all(digs)
        d = shapely.distance(union, pts)
        band = (d <= boundary_width) & ~sets["dig"] & np.isin(mask, [0, 2, 3])
        ambiguous |= np.abs(d - boundary_width) < 1e-3
        mask[band] = 5
    mask[sets["dig"]] = 1
    mask[sets["nogo"] | sets["obstacle"]] = 4
    return mask, ambiguous


def assert_mask(got: np.ndarray, want: np.ndarray, ambiguous: np.ndarray) -> None:
    wrong = (got != want) & ~ambiguous
    assert not wrong.any(), f"{int(wrong.sum())} cells differ, e.g. at {np.argwhere(wrong)[:5].tolist()}: got {got[wrong][:5]} want {want[wrong][:5]}"
    assert ambiguous.mean() < 0.01


def load_truth(name: str) -> list[dict]:
    return json.loads((DATA / f"{name}.truth.json").read_text(encoding="utf-8"))


def independent_undulation(lon, lat):
    """EGM96 N through a plain pyproj CRS transformation (not sitemap.layers.geoid)."""
    egm96()  # makes sure /usr/share/proj is on pyproj's search path
    t = Transformer.from_crs("EPSG:4326+5773", "EPSG:4979", always_xy=True)
    return np.asarray(t.transform(lon, lat, np.zeros_like(np.asarray(lon, dtype=float)))[2])


# -- the Google Earth Pro sample, on a grid at its own site (Zürich Oerlikon) ----------
@pytest.mark.parametrize("epsg", [32632, 2056])  # UTM 32N, and the Swiss CH1903+/LV95 grid
def test_google_earth_pro_sample_mask(epsg):
    truth = load_truth("google_earth_pro_example")
    crs = CRS.from_epsg(epsg)
    to_grid = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    lonlat = np.array([p for t in truth for p in t["exterior"]])
    x, y = to_grid.transform(lonlat[:, 0], lonlat[:, 1])
    grid = make_grid((x.min() - 5, y.min() - 5, x.max() + 5, y.max() + 5), ground=488.0, crs=crs)
    resolved, merged = run(grid, DATA / "google_earth_pro_example.kml")

    roles = [(f.label.split("'")[1], f.role) for f in resolved.features]
    assert roles == [("dig depth=1.2", Role.DIG), ("dig sloped ramp", Role.DIG), ("Deponie West", Role.DUMP), ("no-go Zaun", Role.NOGO)]
    assert isinstance(resolved.features[1].target, SurfaceTarget) and resolved.features[1].target.chosen == "plane"
    assert any("Vermessungspunkt 12" in s for s in resolved.ignored)
    want, amb = expected_mask(grid, truth)
    assert_mask(merged.site["excavation_mask"], want, amb)
    # The ramp's vertex altitudes are MSL (437.8 .. 438.9 m); the target is ellipsoidal.
    ramp = merged.dig[1]
    n = independent_undulation(np.array([8.5442]), np.array([47.41123]))[0]
    assert 47.0 < n < 48.0  # EGM96 in Zürich
    assert ramp["target_min_m"] == pytest.approx(437.8 + n, abs=0.02)
    assert ramp["target_max_m"] == pytest.approx(438.9 + n, abs=0.02)


# -- the same structure on the test grid: mask, pit volume, ramp plane ---------------------
def test_ge_pro_style_on_test_grid_mask_volume_and_ramp():
    truth = load_truth("ge_pro_testsite")
    grid = make_grid()
    resolved, merged = run(grid, DATA / "ge_pro_testsite.kml")
    want, amb = expected_mask(grid, truth)
    assert_mask(merged.site["excavation_mask"], want, amb)
    assert amb.sum() <= 1  # edges sit 2 cm off the cell centres; one centre is 0.7 mm off the band's round corner

    # Pit 15.6 m x 11.5 m x 1.0 m on flat ground: 179.4 m³. Its edges are parallel to the
    # grid axes and its sides whole multiples of the 0.1 m cell, so exactly 156 x 115 cell
    # centres fall inside wherever it sits: no quantisation error; only the ~1 mm lon/lat
    # rounding of the file remains, far below the 0.5 % asked.
    pit = merged.dig[0]
    assert pit["cells"] == 156 * 115
    assert pit["cut_volume_m3"] == pytest.approx(15.6 * 11.5 * 1.0, rel=0.005)
    assert pit["area_m2"] == pytest.approx(179.4, rel=1e-4)
    assert pit["cut_volume_m3"] == pytest.approx(179.4, rel=1e-6)

    # Ramp: a designed plane in MSL; target = plane + N (cell by cell), within 1 cm.
    ramp = truth[1]
    site = merged.site
    rows, cols = np.nonzero(shapely.contains_xy(truth_geometries([ramp], UTM32)[0][1], *grid.cell_centers()))
    x, y = grid.xy(rows, cols)
    msl = 491.5 - 0.15 * (x - (E0 + 20.62)) + 0.02 * (y - (N0 + 5.03))
    lon, lat = Transformer.from_crs(UTM32, "EPSG:4326", always_xy=True).transform(x, y)
    expected = msl + independent_undulation(lon, lat)
    err = np.abs(site["target_elevation"][rows, cols].astype(np.float64) - expected)
    assert err.max() < 0.01
    vol = np.sum(GROUND - expected) * 0.01
    assert merged.dig[1]["cut_volume_m3"] == pytest.approx(vol, rel=1e-3)
    assert merged.totals["cut_volume_m3"] == pytest.approx(179.4 + vol, rel=1e-3)
    assert not merged.warnings
    assert resolved.warnings == ["1 point(s)/line(s) without a role ignored as reference marks (listed under 'ignored')"]


# -- nested folders, MultiGeometry, holes, mixed altitude modes; KML and KMZ --------------
def _nested_checks(resolved, merged, grid):
    truth = load_truth("nested_multigeometry")
    want, amb = expected_mask(grid, truth)
    assert_mask(merged.site["excavation_mask"], want, amb)
    by = {f.label: f for f in resolved.features}
    names = [f.label for f in resolved.features]
    assert [f.role for f in resolved.features].count(Role.DIG) == 4  # pit A, pit B x2, Rampe
    pit_b = [f for f in resolved.features if "'Pit B'" in f.label]
    assert len(pit_b) == 2 and all(f.target == ElevationTarget(491.2, "egm96") for f in pit_b)  # CDATA description
    rampe = next(f for n, f in by.items() if "Rampe" in n)
    assert rampe.role is Role.DIG and isinstance(rampe.target, SurfaceTarget)  # role from folder 'dig'
    assert any("Container" in n and by[n].role is Role.NOGO for n in names)  # CDATA name '<no-go>'
    assert any("Zaun" in n and by[n].is_line and by[n].role is Role.OBSTACLE for n in names)
    assert any("GPS Basis" in s for s in resolved.ignored)
    assert any("Achse Strasse" in s and "line" in s for s in resolved.ignored)
    assert any("Container" in s and "point" in s for s in resolved.ignored)
    codes = set(np.unique(merged.site["excavation_mask"]).tolist())
    assert codes == {0, 1, 2, 3, 4, 5, 6}


def test_nested_kml_mask():
    grid = make_grid()
    resolved, merged = run(grid, DATA / "nested_multigeometry.kml")
    _nested_checks(resolved, merged, grid)
    # Pit A's hole is not dug and gets a boundary ring of 0.5 m inside it.
    x, y = E0 + 11.55, N0 + 11.55  # hole centre
    r, c = grid.rowcol(np.array([x]), np.array([y]))
    assert merged.site["excavation_mask"][r[0], c[0]] == 0
    r, c = grid.rowcol(np.array([E0 + 10.25]), np.array([N0 + 11.55]))
    assert merged.site["excavation_mask"][r[0], c[0]] == 5


def test_nested_kmz_mask(tmp_path):
    grid = make_grid()
    kml = (DATA / "nested_multigeometry.kml").read_bytes()
    kmz = tmp_path / "nested.kmz"
    with zipfile.ZipFile(kmz, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("a_decoy.kml", (DATA / "unknown_role.kml").read_bytes())  # doc.kml wins over the first .kml
        zf.writestr("doc.kml", kml)
        zf.writestr("files/icon.png", b"\x89PNG not really")
    resolved, merged = run(grid, kmz)
    _nested_checks(resolved, merged, grid)
    only = tmp_path / "only.kmz"
    with zipfile.ZipFile(only, "w") as zf:
        zf.writestr("files/readme.txt", "x")
        zf.writestr("design/baustelle.kml", kml)  # no doc.kml: the first .kml
    resolved2, merged2 = run(grid, only)
    assert np.array_equal(merged2.site["excavation_mask"], merged.site["excavation_mask"])


def test_geojson_mask(tmp_path):
    grid = make_grid()
    truth = load_truth("nested_multigeometry")
    feats = []
    for t in truth:
        props = {"role": t["role"], "name": t["name"]}
        if t["role"] == "dig":
            props["depth"] = 1.5
        if t["kind"] == "polygon":
            geom = {"type": "Polygon", "coordinates": [t["exterior"], *t["holes"]]}
        else:
            geom = {"type": "LineString", "coordinates": t["coords"]}
        feats.append({"type": "Feature", "properties": props, "geometry": geom})
    feats.append({"type": "Feature", "properties": {"name": "Messpunkt"}, "geometry": {"type": "Point", "coordinates": [8.5494, 47.4116]}})
    path = tmp_path / "design.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    resolved, merged = run(grid, path)
    want, amb = expected_mask(grid, truth)
    assert_mask(merged.site["excavation_mask"], want, amb)
    assert resolved.datum == "ellipsoidal"  # RFC 7946
    assert merged.totals["cut_volume_m3"] == pytest.approx(1.5 * merged.totals["dig_area_m2"], rel=1e-6)


# -- targets ------------------------------------------------------------------------------
def _write_sloped(tmp_path, ring_xy, h, mode="absolute") -> Path:
    to_ll = Transformer.from_crs(UTM32, "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(np.array([p[0] for p in ring_xy]), np.array([p[1] for p in ring_xy]))
    coords = " ".join(f"{a:.9f},{b:.9f},{z:.4f}" for a, b, z in zip(lon, lat, h))
    path = tmp_path / "sloped.kml"
    path.write_text(
        '<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document><Folder><name>dig</name><Placemark><name>L</name>'
        f"<Polygon><altitudeMode>{mode}</altitudeMode><outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates>"
        "</LinearRing></outerBoundaryIs></Polygon></Placemark></Folder></Document></kml>"
    )
    return path


def test_sloped_vertex_target_reproduces_plane(tmp_path):
    """An L-shaped (non-convex) polygon whose 6 vertex altitudes lie on a tilted plane."""
    grid = make_grid()
    ring = [(5.0, 5.0), (40.0, 5.0), (40.0, 15.0), (20.0, 15.0), (20.0, 30.0), (5.0, 30.0), (5.0, 5.0)]
    ring = [(E0 + a + 0.013, N0 + b + 0.027) for a, b in ring]

    def plane(x, y):
        return 538.0 - 0.08 * (x - E0) + 0.05 * (y - N0)

    path = _write_sloped(tmp_path, ring, [plane(x, y) for x, y in ring])
    resolved, merged = run(grid, path, elevation_datum="ellipsoidal")
    assert resolved.features[0].target.chosen == "plane"
    dig = merged.site["excavation_mask"] == 1
    rows, cols = np.nonzero(dig)
    x, y = grid.xy(rows, cols)
    err = np.abs(merged.site["target_elevation"][rows, cols].astype(np.float64) - plane(x, y))
    assert len(rows) > 50000 and err.max() < 0.01
    # Outside the dig area the target is today's surface.
    assert np.all(merged.site["target_elevation"][~dig] == GROUND)


def test_non_coplanar_vertices_piecewise_linear(tmp_path):
    grid = make_grid()
    ring = [(E0 + a, N0 + b) for a, b in [(5.03, 5.03), (25.03, 5.03), (25.03, 25.03), (5.03, 25.03), (5.03, 5.03)]]
    h = [535.0, 535.0, 537.0, 535.0, 535.0]  # one corner raised 2 m: no plane through all four
    path = _write_sloped(tmp_path, ring, h)
    resolved, merged = run(grid, path, elevation_datum="ellipsoidal")
    target = resolved.features[0].target
    assert target.chosen == "linear"
    t = merged.site["target_elevation"].astype(np.float64)
    dig = merged.site["excavation_mask"] == 1
    assert t[dig].min() >= 535.0 - 1e-4 and t[dig].max() <= 537.0 + 1e-4
    for (x, y), z in zip(ring[:4], h[:4]):  # the surface passes through every vertex
        r, c = grid.rowcol(np.array([x + 0.05 * np.sign(E0 + 15 - x)]), np.array([y + 0.05 * np.sign(N0 + 15 - y)]))
        assert t[r[0], c[0]] == pytest.approx(z, abs=0.02)


@pytest.mark.parametrize(
    "lat, lon, n_published",
    [
        # NGA's EGM96 readme (earth-info.nga.mil, WW15MGH.GRD test data), N in metres.
        (38.6281550, 269.7791550, -31.628),
        (-14.6212170, 305.0211140, -2.969),
        (46.8743190, 102.4487290, -43.575),
        (38.6254730, 359.9995000, 50.066),
        (-0.4667440, 0.0023000, 17.329),
    ],
)
def test_egm96_msl_to_ellipsoidal_matches_nga(lat, lon, n_published):
    g = egm96()
    assert g.grid.endswith("egm96_15.gtx")
    lon = lon - 360.0 if lon > 180 else lon
    h = g.to_ellipsoidal(np.array([lon]), np.array([lat]), np.array([437.8]))[0]
    assert h == pytest.approx(437.8 + n_published, abs=0.05)
    # NGA's sixth point (-23.6174460, 133.8747120, 15.871 m) is 5.6 cm off with PROJ's
    # bilinear interpolation (NGA interpolates the same grid with splines): 15.927 m.


def test_egm96_grid_missing_is_refused():
    """Without the grid pyproj quietly returns heights unchanged; we must refuse instead."""
    import subprocess
    import sys

    code = (
        "from sitemap.layers.geoid import egm96\n"
        "from sitemap.errors import SitemapError\n"
        "try:\n    egm96('/nonexistent/proj')\nexcept SitemapError as e:\n    print('REFUSED', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "REFUSED" in out.stdout and "egm96_15.gtx" in out.stdout


def test_elevation_target_egm96_and_ellipsoidal(tmp_path):
    grid = make_grid()
    ring = "8.54936229,47.41160238 8.54960088,47.41160332 8.54959966,47.41174728 8.54936106,47.41174635 8.54936229,47.41160238"
    path = tmp_path / "e.kml"
    path.write_text(
        f'<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><name>dig elevation=490.0</name><Polygon><outerBoundaryIs><LinearRing>'
        f"<coordinates>{ring}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></kml>"
    )
    _, merged = run(grid, path)
    n = independent_undulation(np.array([8.5495]), np.array([47.41167]))[0]
    t = merged.site["target_elevation"][merged.site["excavation_mask"] == 1]
    assert t.mean() == pytest.approx(490.0 + n, abs=0.01) and np.ptp(t) < 0.01
    _, merged = run(grid, path, elevation_datum="ellipsoidal")
    t = merged.site["target_elevation"][merged.site["excavation_mask"] == 1]
    assert np.allclose(t, 490.0)


def test_depth_uses_ground_band_not_elevation(tmp_path):
    grid = make_grid()
    grid["elevation"][:] = GROUND + 0.4  # e.g. grass/loose material above the bare earth
    path = DATA / "ge_pro_testsite.kml"
    _, merged = run(grid, path)
    pit = merged.dig[0]
    assert pit["target_min_m"] == pytest.approx(GROUND - 1.0, abs=1e-4)
    assert pit["cut_volume_m3"] == pytest.approx(179.4 * 1.4, rel=1e-4)  # cut from today's surface (float32 540.4)


# -- bands --------------------------------------------------------------------------------
def test_occupancy_dig_area_and_passthrough():
    grid = make_grid()
    grid["traversable"][0:20, 0:30] = 0.0  # a steep patch (north-west corner)
    grid["traversable"][0:10, 100:110] = np.nan  # unknown
    _, merged = run(grid, DATA / "nested_multigeometry.kml")
    s = merged.site
    mask, occ = s["excavation_mask"], s["occupancy"]
    assert set(np.unique(occ).tolist()) == {0, 1}
    assert np.all(occ[0:20, 0:30] == 1) and np.all(occ[0:10, 100:110] == 1)
    assert np.all(occ[mask == 4] == 1)
    free = (mask != 4) & (grid["traversable"] == 1)
    assert np.all(occ[free] == 0)
    assert np.array_equal(s["dig_area"] == 1, mask == 1)
    assert "ground" in s and "traversable" in s and np.array_equal(s["elevation"], grid["elevation"])
    assert s.same_grid(grid)


def test_dump_sdf_is_signed_distance():
    res = 0.1
    inside = np.zeros((200, 300), bool)
    inside[50:120, 80:200] = True  # rectangle, edges on cell boundaries
    sdf = signed_distance(inside, res)
    rows, cols = np.indices(inside.shape)
    x, y = (cols + 0.5) * res, (rows + 0.5) * res
    rect = shapely.box(8.0, 5.0, 20.0, 12.0)
    pts = shapely.points(x, y)
    d = shapely.distance(rect.exterior, pts)
    truth = np.where(inside, -d, d)
    assert np.abs(sdf - truth).max() <= res * np.sqrt(2) / 2
    assert np.all(sdf[inside] < 0) and np.all(sdf[~inside] > 0)
    assert np.all(np.isinf(signed_distance(np.zeros((5, 5), bool), res)))


# -- warnings -----------------------------------------------------------------------------
def _kml(tmp_path, name, ring_xy, extra=""):
    to_ll = Transformer.from_crs(UTM32, "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(np.array([E0 + p[0] for p in ring_xy]), np.array([N0 + p[1] for p in ring_xy]))
    coords = " ".join(f"{a:.9f},{b:.9f},0" for a, b in zip(lon, lat))
    path = tmp_path / "w.kml"
    path.write_text(
        f'<kml xmlns="http://www.opengis.net/kml/2.2"><Document><Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing>'
        f"<coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>{extra}</Document></kml>"
    )
    return path


def test_self_intersecting_ring_is_repaired_with_warning(tmp_path):
    grid = make_grid()
    bowtie = [(10.03, 10.03), (30.03, 30.03), (30.03, 10.03), (10.03, 30.03), (10.03, 10.03)]
    resolved, merged = run(grid, _kml(tmp_path, "dig depth=1", bowtie))
    assert any("make_valid" in w for w in resolved.warnings)
    assert merged.dig[0]["area_m2"] == pytest.approx(200.0, rel=1e-3)  # two triangles of 100 m²


def test_partly_outside_and_target_above_ground_warn(tmp_path):
    grid = make_grid()
    ring = [(50.0, 10.03), (70.0, 10.03), (70.0, 20.03), (50.0, 20.03), (50.0, 10.03)]  # half off the map (x 60 is its edge)
    resolved, merged = run(grid, _kml(tmp_path, "dig elevation=600", ring), elevation_datum="ellipsoidal")
    assert any("50.0 % lies outside the map" in w for w in resolved.warnings)
    assert any("above today's ground" in w for w in merged.warnings)
    assert merged.dig[0]["cut_volume_m3"] == 0.0
    assert merged.dig[0]["area_m2"] == pytest.approx(100.0, rel=1e-3)  # the part on the map
    assert merged.dig[0]["cells"] == 100 * 100


@pytest.mark.parametrize(
    "fixture, message",
    [
        ("dig_without_target.kml", "without a target"),
        ("unknown_role.kml", "cannot tell its role"),
        ("unknown_role.geojson", "unknown role 'parking'"),
        ("outside_map.kml", "entirely outside the map"),
        ("no_polygon.kml", "no polygon"),
    ],
)
def test_design_errors(fixture, message):
    with pytest.raises(SitemapError, match=message) as exc:
        run(make_grid(), DATA / fixture)
    assert fixture in str(exc.value) and "\n" not in str(exc.value)
    if "role" in message:
        assert "dig, dump, neutral" in str(exc.value)  # lists the known roles


# -- reading ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, role",
    [
        ("dig", Role.DIG),
        ("Excavate 2", Role.DIG),
        ("Aushub", Role.DIG),
        ("dig1", Role.DIG),
        ("dump", Role.DUMP),
        ("Deponie West", Role.DUMP),
        ("neutral", Role.NEUTRAL),
        ("temp dump", Role.NEUTRAL),
        ("Temp. Dump", Role.NEUTRAL),
        ("no-go", Role.NOGO),
        ("nogo", Role.NOGO),
        ("No Go", Role.NOGO),
        ("no_go Zaun", Role.NOGO),
        ("nodump", Role.NODUMP),
        ("no-dump", Role.NODUMP),
        ("NO_DUMP", Role.NODUMP),
        ("obstacle", Role.OBSTACLE),
        ("Fence", Role.OBSTACLE),
        ("Temporary fence", Role.OBSTACLE),
        ("digital model", None),
        ("Parkplatz", None),
        ("", None),
    ],
)
def test_role_spellings(name, role):
    assert find_role(name) is role


def test_target_spellings():
    assert parse_target("dig depth=1.2").value == 1.2
    assert parse_target("Depth = 1.2 m").value == 1.2
    assert parse_target("elevation=437.5") == parse_target("Elevation: 437,5 m")
    assert parse_target("depth=120cm").value == pytest.approx(1.2)
    assert parse_target("Rampe: Zielhoehe aus den Eckpunkten") is None
    for bad in ("depth=2 ft", "depth=0", "depth=1 elevation=430"):
        with pytest.raises(ValueError):
            parse_target(bad)


def test_coordinates_any_whitespace():
    c = parse_coordinates("\n\t\t8.5,47.4,0 8.6,47.4\t8.6, 47.5, 12.5\n\n8.5,47.4,0 ")
    assert c.shape == (4, 3)
    assert np.isnan(c[1, 2]) and c[2, 2] == 12.5
    for bad in ("", "8.5", "8.5,47.4,0,1", "a,b", "200,47"):
        with pytest.raises(ValueError):
            parse_coordinates(bad)


def test_geojson_3d_polygon_is_sloped_ellipsoidal_target(tmp_path):
    grid = make_grid()
    to_ll = Transformer.from_crs(UTM32, "EPSG:4326", always_xy=True)
    ring = [(E0 + a, N0 + b) for a, b in [(10.02, 10.03), (30.02, 10.03), (30.02, 25.03), (10.02, 25.03), (10.02, 10.03)]]

    def plane(x, y):
        return 537.5 + 0.03 * (x - E0) - 0.04 * (y - N0)

    coords = [[*to_ll.transform(x, y), plane(x, y)] for x, y in ring]
    path = tmp_path / "slope.geojson"
    path.write_text(json.dumps({"type": "Feature", "properties": {"role": "dig"}, "geometry": {"type": "Polygon", "coordinates": [coords]}}))
    resolved, merged = run(grid, path)
    assert resolved.geoid is None  # RFC 7946 heights are ellipsoidal: no geoid needed
    rows, cols = np.nonzero(merged.site["excavation_mask"] == 1)
    x, y = grid.xy(rows, cols)
    assert np.abs(merged.site["target_elevation"][rows, cols] - plane(x, y)).max() < 0.01
