"""From a drawn :class:`Design` to site features: role, geometry in the grid CRS, dig target.

Every problem a user can fix is a one-line SitemapError naming the placemark: a
polygon without a role, a dig area without a target, a polygon entirely off the
map. Softer problems become warnings (part of a polygon off the map, a
self-intersecting ring repaired with ``shapely.make_valid``) and ignored things
become notes (points and role-less lines are reference marks).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, MultiLineString, Polygon, box
from shapely.geometry.base import BaseGeometry

from sitemap.errors import SitemapError
from sitemap.georef import transformer
from sitemap.grid import SiteGrid
from sitemap.layers.config import LayersConfig
from sitemap.layers.design import Design, Drawn, DrawnPolygon
from sitemap.layers.roles import KNOWN_ROLES, Role, WrittenTarget, find_role, make_target, parse_target, role_in_name, strip_targets
from sitemap.layers.targets import DepthTarget, ElevationTarget, SurfaceTarget, Target

LINE_ROLES = (Role.NOGO, Role.OBSTACLE, Role.NODUMP)


@dataclass
class SiteFeature:
    role: Role
    label: str
    geometry: BaseGeometry  # Polygon/MultiPolygon, or (Multi)LineString for fences, in the grid CRS
    target: Target | None = None
    name: str = ""  # the name as drawn, without its target ("Graben Leitung"), for messages

    @property
    def display_name(self) -> str:
        return self.name or self.label

    @property
    def is_line(self) -> bool:
        return self.geometry.geom_type in ("LineString", "MultiLineString")


@dataclass
class Resolved:
    features: list[SiteFeature]
    datum: str
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    geoid: object | None = None  # sitemap.layers.geoid.Geoid, when one was needed


def resolve(design: Design, grid: SiteGrid, cfg: LayersConfig, geoid_factory: Callable[[], object]) -> Resolved:
    """Roles, targets and grid-CRS geometry for every drawn item; raise on what cannot be used."""
    datum = cfg.elevation_datum or design.default_datum
    out = Resolved([], datum, notes=list(design.notes))
    to_grid = transformer(design.crs, grid.crs.to_wkt())
    to_wgs84 = transformer(design.crs, "EPSG:4326") if design.crs != "EPSG:4326" else None
    map_box = box(*grid.bounds)

    def geoid():
        if out.geoid is None:
            out.geoid = geoid_factory()
        return out.geoid

    for item in design.items:
        role = _role(item, design, out.warnings)
        for pt in item.points:
            out.ignored.append(f"{item.label}: point at {_lonlat_text(pt, to_wgs84)} is a reference mark, ignored")
        for k, line in enumerate(item.lines):
            label = _part_label(item, "line", k, len(item.lines))
            if role is None:
                out.ignored.append(f"{label}: line without a role is a reference mark, ignored")
                continue
            if role not in LINE_ROLES:
                out.warnings.append(f"{label}: a line cannot be a {role} area (draw a polygon); ignored")
                continue
            geom = _line(line.coords, to_grid, design, label)
            out.features.append(SiteFeature(role, label, _on_map(geom, map_box, label, design, out.warnings, grid), name=_bare_name(item)))
        if not item.polygons:
            if not (item.points or item.lines):
                out.notes.append(f"{item.label}: no geometry, ignored")
            continue
        if role is None:
            raise SitemapError(
                f"{item.label}: cannot tell its role from its name or folder; name it (or a folder around it) with one of: {KNOWN_ROLES}",
                design.path,
            )
        written = _written_target(item, design) if role is Role.DIG else None
        if role is not Role.DIG and _written_target(item, design, quiet=True) is not None:
            out.notes.append(f"{item.label}: target ignored, only dig areas have one")
        for k, drawn in enumerate(item.polygons):
            label = _part_label(item, "polygon", k, len(item.polygons))
            geom = _polygon(drawn, to_grid, label, design, out.warnings)
            geom = _on_map(geom, map_box, label, design, out.warnings, grid)
            target = None
            if role is Role.DIG:
                target = _target(drawn, written, geom, label, design, cfg, datum, to_grid, to_wgs84, geoid, out.notes)
                _check_terrain_datum(target, grid, label, design)
            out.features.append(SiteFeature(role, label, geom, target, name=_bare_name(item)))
    if not any(not f.is_line for f in out.features):
        found = sum(len(i.points) for i in design.items), sum(len(i.lines) for i in design.items)
        raise SitemapError(f"no polygon in the design (found {found[0]} point(s), {found[1]} line(s)); draw at least one dig polygon", design.path)
    if not any(f.role is Role.DIG for f in out.features):
        out.warnings.append("the design has no dig area")
    if out.ignored:
        out.warnings.append(f"{len(out.ignored)} point(s)/line(s) without a role ignored as reference marks (listed under 'ignored')")
    return out


# -- roles and targets --------------------------------------------------------------
def _role(item: Drawn, design: Design, warnings: list[str] | None = None) -> Role | None:
    """The item's role (docs/layers.md, Roles): an explicit ``role`` property; else a name
    that is or starts with a role; else the nearest folder with a role; else a role word
    inside the name's free text. A leading name role and a folder role that disagree
    give a warning naming both (the name wins); a role word inside free text never
    overrides a folder's role ("Weg entlang Zaun" in folder ``nodump`` stays no-dump)."""
    given = item.properties.get("role")
    if given not in (None, ""):
        role = find_role(str(given))
        if role is None:
            raise SitemapError(f"{item.label}: unknown role '{given}'; known roles: {KNOWN_ROLES}", design.path)
        return role
    named = role_in_name(item.name)
    folder, folder_role = next(((f, r) for f in item.folders if (r := find_role(f)) is not None), (None, None))
    if named is not None and named.leading:
        if folder_role is not None and folder_role is not named.role and warnings is not None:
            warnings.append(f"{item.label}: its name says {named.role}, its folder '{folder}' says {folder_role}; the name wins")
        return named.role
    if folder_role is not None:
        if named is not None and named.role is not folder_role and warnings is not None:
            warnings.append(
                f"{item.label}: the word '{named.word}' ({named.role}) inside its name does not override "
                f"its folder '{folder}' ({folder_role}); start the name with the role to change it"
            )
        return folder_role
    return named.role if named is not None else None


def _bare_name(item: Drawn) -> str:
    """The drawn name without a written target: 'Graben Leitung depth=1.0' -> 'Graben Leitung'."""
    return " ".join(strip_targets(item.name or "").split()) or item.name or ""


def _written_target(item: Drawn, design: Design, quiet: bool = False) -> WrittenTarget | None:
    try:
        for key in ("depth", "elevation"):
            value = item.properties.get(key)
            if value in (None, ""):
                continue
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return make_target(key, value)
            t = parse_target(f"{key}={value}")
            if t is None:
                raise ValueError(f"{key} '{value}' is not a number of metres")
            return t
        for text in (item.name, item.description, *item.folders):
            t = parse_target(text)
            if t is not None:
                return t
    except ValueError as exc:
        if quiet:
            return None
        raise SitemapError(f"{item.label}: {exc}", design.path) from None
    return None


def _has_vertex_altitudes(drawn: DrawnPolygon) -> bool:
    z = drawn.vertices()[:, 2]
    # Google Earth writes ",0" on every vertex of a clamped polygon; all-zero altitudes
    # are "not set", never a design floor at sea level.
    return drawn.altitude_mode == "absolute" and bool(np.isfinite(z).all()) and bool(np.any(z != 0.0))


def _check_terrain_datum(target: Target, grid: SiteGrid, label: str, design: Design) -> None:
    """An absolute target (a height, not a depth) is an ellipsoidal height: the terrain's heights
    must be ellipsoidal too, not of an unknown datum (a LAS file without a vertical CRS).
    A terrain without the tag predates it and was ellipsoidal."""
    datum = grid.tags.get("vertical_datum", "WGS84 ellipsoidal")
    if isinstance(target, DepthTarget) or datum == "WGS84 ellipsoidal":
        return
    raise SitemapError(
        f"{label}: an absolute target ({target.describe()['kind']}) needs the terrain's vertical datum, but the terrain's "
        f"heights are of a {datum} datum (its point cloud had no vertical CRS); rasterize it again with vertical_crs, "
        "or give the target as depth=",
        design.path,
        param="vertical_crs",
    )


def _target(drawn, written, geom, label, design, cfg, datum, to_grid, to_wgs84, geoid, notes) -> Target:
    if written is not None:
        if _has_vertex_altitudes(drawn):
            notes.append(f"{label}: {written.kind}={written.value:g} from its name used, its vertex altitudes ignored")
        if written.kind == "depth":
            return DepthTarget(written.value)
        if datum == "egm96":
            geoid()  # load and verify the grid now, before any output is written
        return ElevationTarget(written.value, datum)  # type: ignore[arg-type]
    if _has_vertex_altitudes(drawn):
        v = drawn.vertices()
        x, y = to_grid.transform(v[:, 0], v[:, 1])
        h = v[:, 2].astype(np.float64)
        if datum == "egm96":
            lon, lat = (v[:, 0], v[:, 1]) if to_wgs84 is None else to_wgs84.transform(v[:, 0], v[:, 1])
            h = geoid().to_ellipsoidal(lon, lat, h)
        poly3d = _with_z(drawn, to_grid, h)
        return SurfaceTarget(np.asarray(x), np.asarray(y), h, poly3d, cfg.sloped_surface, cfg.coplanar_tolerance, datum)
    hint = " (its altitudes are relativeToGround; only absolute altitudes give a target)" if drawn.altitude_mode == "relativeToGround" else ""
    raise SitemapError(
        f"{label}: dig area without a target; write depth=<m> or elevation=<m> in its name or description, or give its vertices absolute altitudes{hint}",
        design.path,
    )


# -- geometry -----------------------------------------------------------------------
def _part_label(item: Drawn, kind: str, k: int, n: int) -> str:
    return item.label if n == 1 else f"{item.label} {kind} {k + 1}"


def _xy(coords: np.ndarray, to_grid) -> np.ndarray:
    x, y = to_grid.transform(coords[:, 0], coords[:, 1])
    xy = np.column_stack([x, y])
    if not np.isfinite(xy).all():
        raise ValueError("coordinates cannot be projected to the grid's CRS")
    return xy


def _with_z(drawn: DrawnPolygon, to_grid, h: np.ndarray) -> Polygon:
    rings, i = [], 0
    for ring in (drawn.exterior, *drawn.interiors):
        xy = _xy(ring, to_grid)
        rings.append(np.column_stack([xy, h[i : i + len(ring)]]))
        i += len(ring)
    poly = Polygon(rings[0], rings[1:])
    return poly if poly.is_valid else shapely.make_valid(poly)


def _polygon(drawn: DrawnPolygon, to_grid, label: str, design: Design, warnings: list[str]) -> BaseGeometry:
    try:
        rings = [_xy(r, to_grid) for r in (drawn.exterior, *drawn.interiors)]
    except ValueError as exc:
        raise SitemapError(f"{label}: {exc}", design.path) from None
    for r in rings:
        if len(np.unique(np.round(r, 6), axis=0)) < 3:
            raise SitemapError(f"{label}: a ring has fewer than 3 distinct vertices", design.path)
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        reason = shapely.is_valid_reason(poly)
        fixed = shapely.make_valid(poly)
        parts = [g for g in shapely.get_parts(fixed) if g.geom_type in ("Polygon", "MultiPolygon")]
        fixed = shapely.union_all(parts) if parts else Polygon()
        warnings.append(f"{label}: invalid ring ({reason}) repaired with shapely.make_valid, area {poly.buffer(0).area:.1f} -> {fixed.area:.1f} m²")
        poly = fixed
    if poly.is_empty or poly.area <= 0:
        raise SitemapError(f"{label}: polygon has no area", design.path)
    return poly


def _line(coords: np.ndarray, to_grid, design: Design, label: str) -> LineString:
    try:
        xy = _xy(coords, to_grid)
    except ValueError as exc:
        raise SitemapError(f"{label}: {exc}", design.path) from None
    line = LineString(xy) if len(xy) >= 2 else LineString()
    if line.is_empty or line.length <= 0:
        raise SitemapError(f"{label}: line has no length", design.path)
    return line


def _on_map(geom: BaseGeometry, map_box: Polygon, label: str, design: Design, warnings: list[str], grid: SiteGrid) -> BaseGeometry:
    """The part of ``geom`` on the map; error if none, warning if some is off it."""
    size = (lambda g: g.length) if isinstance(geom, (LineString, MultiLineString)) else (lambda g: g.area)
    inside = geom.intersection(map_box)
    if inside.is_empty or size(inside) <= 0:
        b = grid.bounds
        raise SitemapError(
            f"{label}: lies entirely outside the map (terrain.tif covers x {b[0]:.1f}..{b[2]:.1f}, y {b[1]:.1f}..{b[3]:.1f} in {grid.crs.name})",
            design.path,
        )
    off = 1.0 - size(inside) / size(geom)
    if off > 1e-9:
        warnings.append(f"{label}: {100 * off:.1f} % lies outside the map; only the part on the map is used")
    return geom


def _lonlat_text(pt: np.ndarray, to_wgs84) -> str:
    lon, lat = pt[0, 0], pt[0, 1]
    if to_wgs84 is not None:
        lon, lat = to_wgs84.transform(lon, lat)
    return f"{lat:.6f} N, {lon:.6f} E"
