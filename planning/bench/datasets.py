"""The five planner benchmark datasets of the paper (§V-A), built from building footprints.

Footprints are any GeoJSON of WGS84 polygons (e.g. OpenStreetMap buildings); only
their geometry is used. Each site is projected with pyproj into the UTM zone of its
own centroid. The datasets follow how the public ``leggedrobotics/digbench``
repository builds its maps (documented in ``docs/plan_files.md``):

``foundations``
    each building's footprint (courtyards filled) is dug; no obstacles, the
    machine may stand anywhere around it.
``exterior``
    the building's surroundings are dug: its axis-aligned box padded by
    ``dig_padding_m`` (3 m) minus the building, which is an obstacle; the map ends
    ``nav_padding_m`` (5 m) further out - ground the machine may drive on but
    need not dig.
``exterior-traversable``
    the same dig area; the building is not dug but may be crossed.
``crops``
    every building (clipped) inside a crop window is dug; the map is the window
    padded by 3 + 5 m.
``exterior-crops``
    streets and open space are dug: the window padded by 3 m minus every
    building, the buildings obstacles, the map the window padded by 3 + 5 m.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pydantic import BaseModel, Field
from pyproj import CRS
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry

from sitemap.errors import SitemapError
from sitemap.georef import transformer, utm_crs_for

DATASETS = ("foundations", "exterior", "exterior-traversable", "crops", "exterior-crops")
CROP_DATASETS = ("crops", "exterior-crops")
OSM_ATTRIBUTION = "© OpenStreetMap contributors, ODbL 1.0"


class DatasetConfig(BaseModel):
    """Margins of the datasets (digbench's values)."""

    dig_padding_m: float = Field(3.0, ge=0, description="dug margin around a building (exterior) / around a crop window")
    nav_padding_m: float = Field(5.0, ge=0, description="drivable margin beyond the dug margin; the map ends there")
    min_dig_area_m2: float = Field(1.0, ge=0, description="dig parts smaller than this (slivers cut by a crop window) are dropped")


@dataclass
class BenchSite:
    """One benchmark problem in a projected CRS (metres)."""

    id: str
    dataset: str
    crs: CRS
    dig: BaseGeometry  # Polygon or MultiPolygon: what must be dug
    obstacles: BaseGeometry | None = None  # where the machine may not stand (None: nothing)
    map_extent: Polygon | None = None  # where the map ends (None: unbounded ground)

    @property
    def dig_area_m2(self) -> float:
        return float(self.dig.area)

    @property
    def n_areas(self) -> int:
        return len(getattr(self.dig, "geoms", [self.dig]))

    def no_drive(self, frame_m: float = 50.0) -> BaseGeometry | None:
        """Beyond the map, as a polygon ring the planner can test footprints against."""
        if self.map_extent is None:
            return None
        x0, y0, x1, y1 = self.map_extent.bounds
        return box(x0 - frame_m, y0 - frame_m, x1 + frame_m, y1 + frame_m).difference(self.map_extent)

    def bounds(self) -> tuple[float, float, float, float]:
        g = self.map_extent if self.map_extent is not None else self.dig
        return tuple(float(v) for v in g.bounds)  # type: ignore[return-value]


# -- reading ---------------------------------------------------------------------------------


@dataclass
class Footprints:
    """Polygons read from a GeoJSON file, in WGS84 lon/lat, with ids and the file's attribution."""

    ids: list[str]
    polygons: list[BaseGeometry]
    attribution: str | None
    path: Path


def _feature_id(feat: dict[str, Any], index: int) -> str:
    # Only geometry is assumed; an id, if the file has one, makes the results readable.
    if feat.get("id") is not None:
        return str(feat["id"])
    props = feat.get("properties") or {}
    for key in ("osm_id", "id", "name", "crop"):
        if props.get(key) is not None:
            return str(props[key])
    return str(index)


def read_footprints(path: str | Path) -> Footprints:
    """Read the polygons of a GeoJSON FeatureCollection (or Feature / bare geometry):
    WGS84 lon/lat (RFC 7946), or in the CRS a legacy ``crs`` member names."""
    path = Path(path)
    if not path.exists():
        raise SitemapError("file not found", path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SitemapError(f"not a GeoJSON file ({exc})", path) from exc
    if not isinstance(doc, dict) or "type" not in doc:
        raise SitemapError("not a GeoJSON object", path)
    if doc["type"] == "FeatureCollection":
        feats = doc.get("features") or []
    elif doc["type"] == "Feature":
        feats = [doc]
    else:
        feats = [{"type": "Feature", "geometry": doc, "properties": {}}]
    from sitemap.layers.geojson import legacy_crs

    crs = legacy_crs(doc, path)
    to_wgs84 = transformer(crs, "EPSG:4326") if crs is not None else None
    ids: list[str] = []
    polys: list[BaseGeometry] = []
    for i, f in enumerate(feats):
        geom = (f or {}).get("geometry")
        if not geom or geom.get("type") not in ("Polygon", "MultiPolygon"):
            continue
        try:
            g = shapely.geometry.shape(geom)
        except (ValueError, TypeError, shapely.errors.GEOSException) as exc:
            raise SitemapError(f"feature {i}: invalid polygon ({exc})", path) from exc
        if not g.is_valid:
            g = shapely.make_valid(g)
            g = shapely.union_all([p for p in getattr(g, "geoms", [g]) if p.geom_type in ("Polygon", "MultiPolygon")])
        if g.is_empty:
            continue
        if to_wgs84 is not None:  # a legacy crs member (e.g. a QGIS export in EPSG:2056)
            g = shapely.transform(g, lambda xy: np.column_stack(to_wgs84.transform(xy[:, 0], xy[:, 1])))
        lon0, lat0, lon1, lat1 = g.bounds
        if not (-180 <= lon0 <= lon1 <= 180 and -90 <= lat0 <= lat1 <= 90):
            raise SitemapError(f"feature {i}: coordinates are not WGS84 longitude/latitude", path)
        ids.append(_feature_id(f, i))
        polys.append(g)
    if not polys:
        raise SitemapError("holds no Polygon or MultiPolygon features", path)
    attribution = doc.get("attribution") if isinstance(doc.get("attribution"), str) else None
    return Footprints(ids, polys, attribution, path)


# -- projection ------------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _utm_for_cell(lon_deg: int, lat_deg: int) -> CRS:
    # pyproj's zone query takes ~0.1 s; whole degrees cannot straddle two plain zones
    # (zones are 6 deg wide and start at multiples of 6), only the Norway/Svalbard exceptions.
    return utm_crs_for(lat_deg + 0.5, lon_deg + 0.5)


def utm_for(geom: BaseGeometry) -> CRS:
    """The UTM zone of a WGS84 geometry's centroid."""
    c = geom.centroid
    if 55.0 <= c.y <= 85.0 and 0.0 <= c.x <= 42.0:  # the exceptions: ask pyproj with the exact point
        return utm_crs_for(c.y, c.x)
    return _utm_for_cell(math.floor(c.x), math.floor(c.y))


def project(geom: BaseGeometry, crs: CRS) -> BaseGeometry:
    """WGS84 lon/lat geometry -> ``crs`` (pyproj, always x/y order)."""
    t = transformer("EPSG:4326", crs.to_wkt())

    def fn(xy: np.ndarray) -> np.ndarray:
        x, y = t.transform(xy[:, 0], xy[:, 1])
        return np.column_stack([x, y])

    return shapely.transform(geom, fn)


def fill_holes(geom: BaseGeometry) -> BaseGeometry:
    """Courtyards become part of the building (digbench's fill_holes)."""
    parts = [Polygon(p.exterior) for p in getattr(geom, "geoms", [geom]) if p.geom_type == "Polygon"]
    return shapely.union_all(parts) if len(parts) > 1 else parts[0]


def _polygonal(g: BaseGeometry, min_area: float) -> BaseGeometry:
    """Only the polygon parts of ``g`` at least ``min_area`` large (a Polygon or MultiPolygon)."""
    parts = [p for p in shapely.get_parts(g) if p.geom_type == "Polygon" and p.area >= min_area]
    if not parts:
        return Polygon()
    return parts[0] if len(parts) == 1 else MultiPolygon(parts)


def _padded_box(g: BaseGeometry, pad: float) -> Polygon:
    x0, y0, x1, y1 = g.bounds
    return box(x0 - pad, y0 - pad, x1 + pad, y1 + pad)


def _pad(window: Polygon, pad: float) -> Polygon:
    # Mitred joins keep a square window square (digbench pads images, not discs).
    return window.buffer(pad, join_style="mitre") if pad > 0 else window


# -- the datasets ----------------------------------------------------------------------------


def building_site(dataset: str, site_id: str, footprint_lonlat: BaseGeometry, cfg: DatasetConfig | None = None, crs: CRS | None = None) -> BenchSite:
    """A foundations / exterior / exterior-traversable site from one footprint."""
    cfg = cfg or DatasetConfig()
    crs = crs or utm_for(footprint_lonlat)
    building = fill_holes(project(footprint_lonlat, crs))
    if dataset == "foundations":
        return BenchSite(site_id, dataset, crs, _polygonal(building, 0.0))
    if dataset not in ("exterior", "exterior-traversable"):
        raise ValueError(f"not a single-building dataset: {dataset}")
    dig = _polygonal(_padded_box(building, cfg.dig_padding_m).difference(building), cfg.min_dig_area_m2)
    extent = _padded_box(building, cfg.dig_padding_m + cfg.nav_padding_m)
    obstacles = building if dataset == "exterior" else None
    return BenchSite(site_id, dataset, crs, dig, obstacles, extent)


class _BuildingIndex:
    """All footprints projected into one CRS, with an STR-tree for window queries."""

    def __init__(self, footprints: Footprints, crs: CRS) -> None:
        self.polys = [fill_holes(project(p, crs)) for p in footprints.polygons]
        self.tree = shapely.STRtree(self.polys)

    def within(self, region: BaseGeometry) -> list[BaseGeometry]:
        return [self.polys[i] for i in self.tree.query(region, predicate="intersects")]


def crop_site(dataset: str, site_id: str, window_lonlat: BaseGeometry, index: _BuildingIndex, crs: CRS, cfg: DatasetConfig | None = None) -> BenchSite:
    """A crops / exterior-crops site from one crop window."""
    cfg = cfg or DatasetConfig()
    window = project(window_lonlat, crs)
    if window.geom_type != "Polygon":
        window = max(shapely.get_parts(window), key=lambda p: p.area)
    extent = _pad(window, cfg.dig_padding_m + cfg.nav_padding_m)
    near = index.within(extent)
    buildings = shapely.union_all(near) if near else Polygon()
    if dataset == "crops":
        dig = _polygonal(buildings.intersection(window), cfg.min_dig_area_m2)
        return BenchSite(site_id, dataset, crs, dig, None, extent)
    if dataset == "exterior-crops":
        # Buildings beyond the window but on the map are obstacles too (digbench's image
        # would dig through them; a real machine cannot).
        dig = _polygonal(_pad(window, cfg.dig_padding_m).difference(buildings), cfg.min_dig_area_m2)
        obstacles = _polygonal(buildings.intersection(extent), 0.0)
        return BenchSite(site_id, dataset, crs, dig, None if obstacles.is_empty else obstacles, extent)
    raise ValueError(f"not a crop dataset: {dataset}")


def build_sites(
    dataset: str,
    footprints: Footprints,
    crops: Footprints | None = None,
    cfg: DatasetConfig | None = None,
    limit: int | None = None,
) -> list[BenchSite]:
    """The sites of ``dataset`` (the first ``limit`` in file order); empty dig areas are skipped."""
    if dataset not in DATASETS:
        raise SitemapError(f"unknown dataset '{dataset}' (one of: {', '.join(DATASETS)})")
    cfg = cfg or DatasetConfig()
    sites: list[BenchSite] = []
    if dataset in CROP_DATASETS:
        if crops is None:
            raise SitemapError(f"dataset {dataset} needs crop windows (--crops WINDOWS.geojson)")
        indices: dict[str, _BuildingIndex] = {}
        for cid, win in zip(crops.ids, crops.polygons):
            crs = utm_for(win)
            key = crs.to_wkt()
            if key not in indices:
                indices[key] = _BuildingIndex(footprints, crs)
            site = crop_site(dataset, cid, win, indices[key], crs, cfg)
            if not site.dig.is_empty:
                sites.append(site)
            if limit is not None and len(sites) >= limit:
                break
        return sites
    for fid, poly in zip(footprints.ids, footprints.polygons):
        site = building_site(dataset, fid, poly, cfg)
        if not site.dig.is_empty:
            sites.append(site)
        if limit is not None and len(sites) >= limit:
            break
    return sites


def attribution(*sources: Footprints | None) -> str | None:
    """The data licence line to carry into every output (the files' own ``attribution`` members)."""
    lines: list[str] = []
    osm = False
    for s in sources:
        if s is None or not s.attribution:
            continue
        if "openstreetmap" in s.attribution.lower():
            osm = True  # one canonical ODbL notice, whatever spelling the file uses
        elif s.attribution not in lines:
            lines.append(s.attribution)
    if osm:
        lines.insert(0, f"Building footprints {OSM_ATTRIBUTION}")
    return "; ".join(lines) or None


def iter_parts(geom: BaseGeometry) -> Iterable[Polygon]:
    """The polygons of a Polygon / MultiPolygon."""
    return [p for p in shapely.get_parts(geom) if p.geom_type == "Polygon" and not p.is_empty]
