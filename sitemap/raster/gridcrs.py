"""The grid CRS and what the heights are: the cloud's CRS (or the ``crs`` parameter)
-> a projected grid CRS in metres, and the source CRS the points are transformed from.

Heights: the grid is always in metres, heights WGS84 ellipsoidal metres where the
file says what its heights are. Geocentric and geographic-3D input is ellipsoidal
already. A vertical CRS (a compound CRS in the WKT, GeoTIFF VerticalCSTypeGeoKey /
VerticalUnitsGeoKey, or ``vertical_crs``) is converted by PROJ with the geoid grid
proj-data ships (EGM96: ``egm96_15.gtx``; :mod:`sitemap.raster.reproject`). A file
with no vertical information keeps its heights' datum (reported as unknown), with z
taken in the GeoTIFF vertical unit if given, else in the horizontal unit (LAS
practice), converted to metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pyproj import CRS, Transformer

from sitemap.errors import SitemapError
from sitemap.raster.crs import compound, horizontal_crs, is_metric_projected, parse_user_crs, same_crs, to_2d
from sitemap.raster.source import CloudSource


@dataclass(frozen=True)
class Heights:
    """What the file's z is and how it becomes the grid's height (always metres)."""

    datum: str  # of the grid's heights: ELLIPSOIDAL or "unknown"
    source: str  # what the file's z is, e.g. "EGM96 height (US survey foot)", "ellipsoidal (geocentric)"
    record: str  # where that came from: the CRS record, GeoTIFF keys, vertical_crs, or "none"
    z_to_m: float = 1.0  # metres per file z unit where z is only rescaled (no vertical transformation)

    @property
    def ellipsoidal(self) -> bool:
        return self.datum == ELLIPSOIDAL


ELLIPSOIDAL = "WGS84 ellipsoidal"


def choose_grid_crs(source: CloudSource, requested: str | None, vertical: str | None = None) -> tuple[CRS, CRS, str, Heights]:
    """(source CRS, grid CRS, reason, heights). ``requested`` is the ``crs`` parameter: None or
    ``auto`` (the cloud's own CRS if projected in metres, else the UTM zone of its centroid),
    ``utm``, or an EPSG code / WKT; for a file without a CRS record it is the file's CRS and the
    grid follows the default rule. ``vertical`` (``vertical_crs``): the heights' CRS, or
    ``ellipsoidal``. The source CRS returned is the one points are transformed from: 3-D
    (compound, geocentric or geographic 3-D) when the heights are converted by PROJ."""
    from sitemap.georef import utm_crs_for

    key = (requested or "auto").strip().lower()
    req = parse_user_crs(requested) if key not in ("auto", "utm") else None  # type: ignore[arg-type]
    src = source.crs
    if src is None:
        if req is None:
            raise SitemapError("has no CRS record (neither WKT nor GeoTIFF VLR); set crs to say what the coordinates are", source.path, param="crs")
        src, req = req, None
        source.crs_record = "none (taken from the crs parameter)"
    h = horizontal_crs(src)
    if not (h.is_projected or h.is_geographic or h.is_geocentric):
        raise SitemapError(f"CRS '{src.name}' is neither projected, geographic nor geocentric; set crs", source.path, param="crs")
    if req is not None:
        grid, reason = horizontal_crs(req), "the crs parameter"
        if not is_metric_projected(grid):
            unit = grid.axis_info[0].unit_name if grid.axis_info else "?"
            raise SitemapError(f"crs: the grid CRS must be projected in metres (got '{grid.name}' in {unit}); heights and cells are metres", param="crs")
    elif key == "auto" and is_metric_projected(src):
        grid, reason = h if len(h.axis_info) == 2 else to_2d(h), "the cloud's own projected CRS"
    else:
        lon, lat = _centroid_lonlat(source, src)
        why = "crs=utm" if key == "utm" else ("the cloud's CRS is not in metres" if h.is_projected else "the cloud's CRS is not projected")
        try:
            grid = utm_crs_for(lat, lon)
        except ValueError:
            raise SitemapError(
                f"the cloud's centre (lon {lon:.4f}, lat {lat:.4f}) has no UTM zone; is its CRS right? else set crs", source.path, param="crs"
            ) from None
        reason = f"UTM zone of the cloud's centroid ({why})"
    src3d, heights = source_heights(source, src, vertical)
    return src3d, grid, reason, heights


def source_heights(source: CloudSource, src: CRS, vertical: str | None) -> tuple[CRS, Heights]:
    """The CRS points are transformed from and what their heights are (see :class:`Heights`)."""
    horizontal = horizontal_crs(src)
    three_d = src.is_geocentric or (not src.is_compound and len(src.axis_info) == 3)
    z_unit = source.z_unit or (horizontal.axis_info[0].unit_name, float(horizontal.axis_info[0].unit_conversion_factor))
    if horizontal.is_geographic and source.z_unit is None:
        z_unit = ("metre", 1.0)  # degrees say nothing about z; LAS practice for lon/lat files is metres
    if vertical is not None and vertical.strip():
        if three_d:
            raise SitemapError(
                f"vertical_crs: the file's CRS '{src.name}' is 3-D (its heights are ellipsoidal already); leave vertical_crs unset",
                source.path,
                param="vertical_crs",
            )
        if vertical.strip().lower() == "ellipsoidal":
            return horizontal, Heights(ELLIPSOIDAL, f"ellipsoidal ({z_unit[0]})", "vertical_crs", z_unit[1])
        vcs = parse_user_crs(vertical, "vertical_crs")
        if vcs.is_compound:
            vcs = vcs.sub_crs_list[1]
        if not vcs.is_vertical:
            raise SitemapError(
                f"vertical_crs: '{vcs.name}' is not a vertical CRS (give e.g. EPSG:5773 for EGM96 heights, or 'ellipsoidal')", param="vertical_crs"
            )
        return compound(horizontal, vcs), Heights(ELLIPSOIDAL, vcs.name, "vertical_crs")
    if src.is_geocentric:
        return src, Heights(ELLIPSOIDAL, "ellipsoidal (geocentric)", source.crs_record)
    if three_d:
        return src, Heights(ELLIPSOIDAL, "ellipsoidal (3-D CRS)", source.crs_record)
    if src.is_compound:
        return src, Heights(ELLIPSOIDAL, src.sub_crs_list[1].name, f"compound CRS ({source.crs_record})")
    return src, Heights("unknown", f"no vertical CRS; z in {z_unit[0]}", "none", z_unit[1])


def area_of_use_warnings(source: CloudSource, src: CRS, grid: CRS) -> list[str]:
    """A warning for each CRS whose area of use the cloud's centre lies far outside of."""
    try:
        lon, lat = _centroid_lonlat(source, src)
    except SitemapError:
        return []
    out = []
    for what, crs in (("the cloud's CRS", horizontal_crs(src)), ("the grid CRS", grid)):
        if what == "the grid CRS" and same_crs(crs, horizontal_crs(src)):
            break
        aou = crs.area_of_use
        if aou is None or aou.west > aou.east:  # none given, or across the antimeridian
            continue
        mx, my = max(1.0, 0.25 * (aou.east - aou.west)), max(1.0, 0.25 * (aou.north - aou.south))
        if not (aou.west - mx <= lon <= aou.east + mx and aou.south - my <= lat <= aou.north + my):
            out.append(
                f"the cloud's centre (lon {lon:.4f}, lat {lat:.4f}) lies far outside the area of use of {what} '{crs.name}' "
                f"({aou.name}: lon {aou.west:g}..{aou.east:g}, lat {aou.south:g}..{aou.north:g}); is the CRS right?"
            )
    return out


def _centroid_lonlat(source: CloudSource, src: CRS) -> tuple[float, float]:
    centre = (source.mins + source.maxs) / 2.0
    h = horizontal_crs(src)
    t = Transformer.from_crs(h, CRS.from_epsg(4979) if h.is_geocentric else h.geodetic_crs, always_xy=True)
    lon, lat, *_ = t.transform(*centre[: 3 if h.is_geocentric else 2])
    if not (np.isfinite(lon) and np.isfinite(lat)):
        raise SitemapError("header bounds do not transform to a latitude/longitude; is the CRS right?", source.path, param="crs")
    return float(lon), float(lat)
