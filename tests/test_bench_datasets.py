"""The five benchmark datasets from known footprints: dig areas, obstacles and map extents."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pyproj import CRS, Transformer
from shapely.geometry import Polygon, box, mapping

from planning.bench.datasets import OSM_ATTRIBUTION, attribution, build_sites, building_site, read_footprints, utm_for
from sitemap.errors import SitemapError

UTM32 = CRS.from_epsg(32632)
E0, N0 = 465000.0, 5247000.0  # central Zürich in UTM 32N
_to_ll = Transformer.from_crs(UTM32, "EPSG:4326", always_xy=True)


def lonlat(poly: Polygon) -> Polygon:
    """A UTM 32N polygon as WGS84 lon/lat (the footprints' CRS)."""
    ext = np.array(_to_ll.transform(*np.asarray(poly.exterior.coords).T)).T
    holes = [np.array(_to_ll.transform(*np.asarray(r.coords).T)).T for r in poly.interiors]
    return Polygon(ext, holes)


def square(x: float, y: float, side: float) -> Polygon:
    return box(E0 + x, N0 + y, E0 + x + side, N0 + y + side)


def write_fc(path: Path, polys: list[Polygon], **members) -> Path:
    feats = [{"type": "Feature", "properties": {}, "geometry": mapping(lonlat(p))} for p in polys]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats, **members}))
    return path


def test_foundation_is_the_footprint_with_courtyards_filled():
    ring = square(0, 0, 40)
    court = Polygon(ring.exterior.coords, [square(10, 10, 10).exterior.coords])
    site = building_site("foundations", "a", lonlat(court), crs=UTM32)
    assert site.obstacles is None and site.map_extent is None
    assert site.dig.area == pytest.approx(1600.0, rel=1e-9)  # the 100 m² courtyard is dug too
    assert site.dig.symmetric_difference(ring).area < 1e-6


def test_exterior_is_a_3m_ring_with_the_building_an_obstacle():
    b = square(0, 0, 40)
    site = building_site("exterior", "a", lonlat(b), crs=UTM32)
    assert site.dig.area == pytest.approx(46**2 - 40**2, rel=1e-9)
    assert site.dig.symmetric_difference(square(-3, -3, 46).difference(b)).area < 1e-6
    assert site.obstacles.symmetric_difference(b).area < 1e-6
    # The map ends 5 m beyond the dug margin: the drivable ring of digbench.
    assert site.map_extent.symmetric_difference(square(-8, -8, 56)).area < 1e-6


def test_exterior_traversable_has_no_obstacle():
    b = square(0, 0, 40)
    site = building_site("exterior-traversable", "a", lonlat(b), crs=UTM32)
    assert site.obstacles is None
    assert site.dig.area == pytest.approx(46**2 - 40**2, rel=1e-9)
    assert site.map_extent.symmetric_difference(square(-8, -8, 56)).area < 1e-6


def test_crops_dig_buildings_inside_the_window(tmp_path: Path):
    buildings = [square(10, 10, 20), square(50, 50, 30), square(90, 20, 20)]  # the last one crosses the window's east edge
    fp = read_footprints(write_fc(tmp_path / "b.geojson", buildings, attribution="Building footprints (c) OpenStreetMap contributors"))
    win = read_footprints(write_fc(tmp_path / "w.geojson", [square(0, 0, 100)]))
    (site,) = build_sites("crops", fp, win)
    assert site.crs == UTM32
    assert site.dig.area == pytest.approx(400 + 900 + 200, rel=1e-6)  # 10 m of the third building lie inside
    assert site.n_areas == 3 and site.obstacles is None
    assert site.map_extent.area == pytest.approx(116**2, rel=1e-6)
    (ext,) = build_sites("exterior-crops", fp, win)
    # Streets and open space: the window padded 3 m minus every building on the map.
    assert ext.dig.area == pytest.approx(106**2 - 400 - 900 - 13 * 20, rel=1e-6)  # the third building up to x = 103
    assert ext.obstacles.area == pytest.approx(400 + 900 + 18 * 20, rel=1e-6)  # ... and on the map up to x = 108
    assert ext.map_extent.symmetric_difference(site.map_extent).area < 1e-6
    assert attribution(fp, win).startswith(f"Building footprints {OSM_ATTRIBUTION}")


def test_crop_datasets_need_windows(tmp_path: Path):
    fp = read_footprints(write_fc(tmp_path / "b.geojson", [square(0, 0, 30)]))
    with pytest.raises(SitemapError, match="--crops"):
        build_sites("crops", fp)
    with pytest.raises(SitemapError, match="unknown dataset"):
        build_sites("pits", fp)


def test_utm_zone_comes_from_the_data():
    assert utm_for(box(-74.01, 40.70, -74.0, 40.71)) == CRS.from_epsg(32618)  # Manhattan
    assert utm_for(box(151.20, -33.87, 151.21, -33.86)) == CRS.from_epsg(32756)  # Sydney
    assert utm_for(lonlat(square(0, 0, 30))) == UTM32


def test_read_footprints_ids_limit_and_errors(tmp_path: Path):
    p = tmp_path / "f.geojson"
    feats = [
        {"type": "Feature", "id": "w1", "properties": {}, "geometry": mapping(lonlat(square(0, 0, 30)))},
        {"type": "Feature", "properties": {"osm_id": "way/2"}, "geometry": mapping(lonlat(square(100, 0, 30)))},
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [8.5, 47.3]}},
        {"type": "Feature", "properties": {}, "geometry": mapping(lonlat(square(200, 0, 30)))},
    ]
    p.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    fp = read_footprints(p)
    assert fp.ids == ["w1", "way/2", "3"] and fp.attribution is None
    assert [s.id for s in build_sites("foundations", fp, limit=2)] == ["w1", "way/2"]
    bad = tmp_path / "bad.geojson"
    bad.write_text("nope")
    with pytest.raises(SitemapError, match="not a GeoJSON"):
        read_footprints(bad)
    utm = tmp_path / "utm.geojson"
    utm.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, "geometry": mapping(square(0, 0, 30))}]}))
    with pytest.raises(SitemapError, match="not WGS84"):
        read_footprints(utm)


def test_shipped_copies_carry_the_odbl_attribution():
    root = Path(__file__).resolve().parents[1] / "data" / "benchmarks"
    assert "© OpenStreetMap contributors, ODbL 1.0" in (root / "README.md").read_text(encoding="utf-8")
    fp = read_footprints(root / "zurich_foundations_dev.geojson")
    assert len(fp.polygons) == 663 and "OpenStreetMap" in fp.attribution


def test_footprints_in_a_legacy_crs_member_are_reprojected(tmp_path: Path):
    """A QGIS export in the Swiss LV95 grid (legacy ``crs`` member, EPSG:2056) gives the
    same sites as the WGS84 file: a 30 m square stays 900 m², where it was drawn."""
    to_lv95 = Transformer.from_crs(UTM32, "EPSG:2056", always_xy=True)
    sq = square(10, 20, 30)
    lv95 = Polygon(np.array(to_lv95.transform(*np.asarray(sq.exterior.coords).T)).T)
    p = tmp_path / "lv95.geojson"
    p.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::2056"}},
                "features": [{"type": "Feature", "properties": {}, "geometry": mapping(lv95)}],
            }
        )
    )
    (site,) = build_sites("foundations", read_footprints(p))
    (ref,) = build_sites("foundations", read_footprints(write_fc(tmp_path / "wgs84.geojson", [sq])))
    assert site.crs == ref.crs and abs(site.dig.area - 900.0) < 0.01
    assert site.dig.hausdorff_distance(ref.dig) < 0.01  # pyproj's CH1903+ pipelines agree to mm
    bad = tmp_path / "bad_crs.geojson"
    bad.write_text(json.dumps({"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:999999"}}, "features": []}))
    with pytest.raises(SitemapError, match="unknown crs"):
        read_footprints(bad)
