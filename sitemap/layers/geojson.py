"""GeoJSON (RFC 7946) with a ``role`` property -> :class:`Design`, for users who draw in QGIS.

Coordinates are WGS84 lon/lat and heights ellipsoidal (RFC 7946 §4). A legacy
``crs`` member (GeoJSON 2008, still written by some QGIS exports) is honoured
through pyproj. Properties read: ``role`` (else ``name``), ``depth``,
``elevation``, ``name``, ``description``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from sitemap.errors import SitemapError
from sitemap.layers.design import Design, Drawn, DrawnLine, DrawnPolygon
from sitemap.layers.kml import MAX_KML_BYTES, _read_limited

_CRS84 = {"urn:ogc:def:crs:ogc:1.3:crs84", "urn:ogc:def:crs:epsg::4326", "epsg:4326", "crs84", "ogc:crs84"}


def legacy_crs(doc: dict[str, Any], path: Path) -> str | None:
    """The CRS a legacy ``crs`` member names (GeoJSON 2008, still written by some QGIS
    exports), or None for RFC 7946 WGS84 lon/lat; an unknown name is an error."""
    legacy = doc.get("crs")
    if not isinstance(legacy, dict):
        return None
    name = str((legacy.get("properties") or {}).get("name", ""))
    if not name or name.lower() in _CRS84:
        return None
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        CRS.from_user_input(name)
    except CRSError:
        raise SitemapError(f"unknown crs '{name}'", path) from None
    return name


def read_geojson(path: str | Path) -> Design:
    path = Path(path)
    raw = _read_limited(path)
    assert len(raw) <= MAX_KML_BYTES
    try:
        doc = json.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise SitemapError("not a UTF-8 text file", path) from None
    except json.JSONDecodeError as exc:
        raise SitemapError(f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", path) from None
    if not isinstance(doc, dict) or doc.get("type") not in ("FeatureCollection", "Feature"):
        raise SitemapError("expected a GeoJSON FeatureCollection or Feature (with a 'role' property)", path)
    crs, notes = "EPSG:4326", []
    legacy = legacy_crs(doc, path)
    if legacy is not None:
        crs = legacy
        notes.append(f"coordinates in the legacy crs member's {legacy}, not RFC 7946 WGS84")
    features = doc.get("features") if doc["type"] == "FeatureCollection" else [doc]
    if not isinstance(features, list):
        raise SitemapError("'features' must be a list", path)
    geographic = crs == "EPSG:4326"
    items = []
    for i, f in enumerate(features, start=1):
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise SitemapError(f"feature {i} is not a GeoJSON Feature", path)
        props = {str(k).lower(): v for k, v in (f.get("properties") or {}).items()}
        item = Drawn(
            name=str(props.get("name") or ""),
            description=str(props.get("description") or ""),
            properties=props,
            index=i,
            kind="feature",
        )
        if f.get("geometry") is None:
            notes.append(f"{item.label}: no geometry, ignored")
        else:
            try:
                _geometry(f["geometry"], item, geographic)
            except (ValueError, TypeError, KeyError) as exc:
                raise SitemapError(f"{item.label}: invalid geometry ({exc})", path) from None
        items.append(item)
    return Design(path=path, format="geojson", items=items, crs=crs, default_datum="ellipsoidal", notes=notes)


def _geometry(g: dict[str, Any], item: Drawn, geographic: bool) -> None:
    kind, coords = g["type"], g.get("coordinates")
    if kind == "GeometryCollection":
        for sub in g["geometries"]:
            _geometry(sub, item, geographic)
    elif kind == "Polygon":
        item.polygons.append(_polygon(coords, geographic))
    elif kind == "MultiPolygon":
        item.polygons.extend(_polygon(p, geographic) for p in coords)
    elif kind == "LineString":
        item.lines.append(DrawnLine(_positions(coords, geographic), _mode(coords)))
    elif kind == "MultiLineString":
        item.lines.extend(DrawnLine(_positions(c, geographic), _mode(c)) for c in coords)
    elif kind == "Point":
        item.points.append(_positions([coords], geographic))
    elif kind == "MultiPoint":
        item.points.append(_positions(coords, geographic))
    else:
        raise ValueError(f"unknown geometry type {kind!r}")


def _polygon(rings: list, geographic: bool) -> DrawnPolygon:
    if not rings:
        raise ValueError("polygon without rings")
    arrays = [_positions(r, geographic) for r in rings]
    # RFC 7946 heights are ellipsoidal and absolute: a polygon with heights on every vertex is "absolute".
    mode = "absolute" if all(np.isfinite(a[:, 2]).all() for a in arrays) else "clampToGround"
    return DrawnPolygon(arrays[0], arrays[1:], mode)  # type: ignore[arg-type]


def _mode(coords: list) -> str:
    return "absolute" if coords and all(len(c) >= 3 for c in coords) else "clampToGround"


def _positions(coords: list, geographic: bool) -> np.ndarray:
    if not isinstance(coords, list) or not coords:
        raise ValueError("empty coordinates")
    out = np.full((len(coords), 3), np.nan)
    for i, c in enumerate(coords):
        if not isinstance(c, list) or len(c) < 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in c):
            raise ValueError(f"position {c!r} must be [x, y] or [x, y, z] numbers")
        out[i, : min(3, len(c))] = c[:3]
    if not np.isfinite(out[:, :2]).all():
        raise ValueError("non-finite coordinate")
    if geographic and ((np.abs(out[:, 0]) > 180).any() or (np.abs(out[:, 1]) > 90).any()):
        raise ValueError("coordinates are not lon, lat in degrees (RFC 7946 GeoJSON is WGS84)")
    return out
