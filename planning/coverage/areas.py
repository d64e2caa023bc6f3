"""Step 1: dig areas and constraint regions from ``site.tif`` as polygons.

Mask codes (band ``excavation_mask``, CONTRACTS §4): 1 dig, 2 permanent dump,
3 neutral, 4 no-go, 5 boundary, 6 no-dump. Rasters are polygonised with
``rasterio.features.shapes`` and merged with shapely; pixel staircases are
simplified by one grid cell (``simplify_tolerance_m``) so the sweep of the
Boustrophedon decomposition sees the designed outline, not every pixel step.

* dig areas: code 1, minus obstacles; each connected polygon (holes = no-go,
  obstacles, occupied cells inside) is planned on its own.
* obstacles (no drive, no dig; the footprint with margin must not touch them):
  code 4 and ``occupancy`` > 0 on *surveyed* ground (finite ``elevation``): a
  non-traversable cell with data is something real (a 5 cm fence post is one cell),
  so single cells are kept.
* no-drive: ``traversable`` == 0 where the band exists, and **unknown ground**:
  cells without any elevation data (a sparse LiDAR map leaves thousands of such
  specks). Unknown is not known to be safe, so poses never stand on it, but it is
  not an obstacle either: inside a dig area it is still dug (the design says so),
  outside it only blocks standing. Everything outside the region of interest is
  no-drive too.
* dump: code 2.

Only the region of interest is polygonised: the dig cells' bounding box grown by
``margin`` (reach + footprint + lane extension + a drive margin, see
``plan_site``); a surveyed site is mostly far-away speckle that cannot matter.
Obstacle and no-drive rasters are polygonised on that window, merged and
simplified by half a cell with topology preserved (a 1-cell post stays a square).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from rasterio import features
from rasterio.transform import array_bounds
from rasterio.windows import Window
from rasterio.windows import transform as window_transform
from scipy import ndimage
from shapely.geometry import MultiPolygon, Polygon, box, shape
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from planning.coverage.geometry import clean, robust
from sitemap.grid import SiteGrid

DIG, DUMP, NEUTRAL, NOGO, BOUNDARY, NODUMP = 1, 2, 3, 4, 5, 6


@dataclass
class SiteRegions:
    dig: MultiPolygon
    dump: BaseGeometry | None
    obstacles: BaseGeometry | None
    no_drive: BaseGeometry | None
    warnings: list[str] = field(default_factory=list)
    unknown_share: float = 0.0  # share of the region of interest left unknown (no data, not bridged)


def mask_polygons(mask: np.ndarray, transform, simplify: float = 0.0, min_area: float = 0.0, merge: bool = True) -> MultiPolygon:
    """Polygons (CRS coordinates) of the True cells of a boolean raster.

    ``merge=False`` skips the union: ``features.shapes`` already returns each
    4-connected region as one polygon (with its holes), so for thousands of specks
    only each part is simplified (topology kept: a 1-cell post stays a square). Parts
    touching diagonally may then overlap by less than ``simplify`` - fine for the
    collision tests, which take them one by one.
    """
    m = np.asarray(mask, dtype=np.uint8)
    if not m.any():
        return MultiPolygon()
    polys = [shape(geom) for geom, val in features.shapes(m, mask=m.astype(bool), transform=transform, connectivity=4) if val == 1]
    if not merge:
        parts = np.asarray(polys, dtype=object)
        if simplify > 0:
            parts = shapely.simplify(parts, simplify, preserve_topology=True)
        return MultiPolygon([p for p in parts if isinstance(p, Polygon) and p.area > min_area])
    u = unary_union(polys)
    if simplify > 0:
        u = u.simplify(simplify, preserve_topology=True)
    parts = [p for p in shapely.get_parts(u) if isinstance(p, Polygon) and p.area > min_area]
    return MultiPolygon(parts)


def _or_none(g: BaseGeometry) -> BaseGeometry | None:
    return None if g is None or g.is_empty else g


def _window(site: SiteGrid, dig: np.ndarray, margin: float | None) -> tuple[slice, slice]:
    """Rows/cols of the region of interest: the dig cells' bounding box grown by ``margin``."""
    h, w = site.shape
    if margin is None or not dig.any():
        return slice(0, h), slice(0, w)
    rows, cols = np.nonzero(dig)
    k = int(np.ceil(margin / site.resolution))
    return slice(max(int(rows.min()) - k, 0), min(int(rows.max()) + k + 1, h)), slice(max(int(cols.min()) - k, 0), min(int(cols.max()) + k + 1, w))


def regions_from_grid(
    site: SiteGrid, simplify: float | None = None, min_area: float = 1.0, margin: float | None = None, bridge_gaps: float = 0.0
) -> SiteRegions:
    """Dig areas, dump areas, obstacles and no-drive regions of a site grid.

    ``margin``: only the dig cells' bounding box grown by this much (m) is read for
    obstacles and no-drive ground, the rest is no-drive; None reads the whole grid.
    ``bridge_gaps``: radius (m) of the unknown gaps in drivable ground a pose may stand
    over (0: every unknown cell is no-drive).
    """
    res = site.resolution
    tol = res if simplify is None else simplify
    fine = min(tol, res / 2)  # obstacles: half a cell keeps 1-cell posts square
    full_mask = np.nan_to_num(np.asarray(site["excavation_mask"], dtype=np.float64), nan=0.0).astype(np.int64)
    rs, cs = _window(site, full_mask == DIG, margin)
    win = Window(cs.start, rs.start, cs.stop - cs.start, rs.stop - rs.start)
    wt = window_transform(win, site.transform)
    mask = full_mask[rs, cs]
    known = np.ones(mask.shape, dtype=bool)
    if "elevation" in site:
        known = np.isfinite(np.asarray(site["elevation"], dtype=np.float64)[rs, cs])
    trav_ok = np.ones(mask.shape, dtype=bool)
    if "traversable" in site:
        trav_ok = np.nan_to_num(np.asarray(site["traversable"], dtype=np.float64)[rs, cs], nan=0.0) > 0
    # Obstacles: no-go and cells occupied by something on surveyed, traversable ground
    # (a parked machine, a designed obstacle). Non-traversable terrain is no-drive
    # instead: inside a dig area it is dug all the same (a mound), outside it blocks
    # standing exactly as an obstacle does. Single cells are kept (a fence post).
    blocked = mask == NOGO
    if "occupancy" in site:
        occ = np.nan_to_num(np.asarray(site["occupancy"], dtype=np.float64)[rs, cs], nan=0.0) > 0
        blocked |= occ & known & trav_ok
    unknown = ~known
    if bridge_gaps > 0 and unknown.any():
        # Scan shadows a track spans: unknown cells that a closing of the drivable
        # ground by a disk of radius ``bridge_gaps`` fills (surrounded by drivable cells).
        k = int(round(bridge_gaps / res))
        if k > 0:
            yy, xx = np.ogrid[-k : k + 1, -k : k + 1]
            disk = xx * xx + yy * yy <= k * k
            drivable = known & trav_ok & ~blocked
            unknown &= ~ndimage.binary_closing(drivable, structure=disk, border_value=1)
    no_drive = (unknown | (known & ~trav_ok)) & ~blocked
    obstacles = mask_polygons(blocked, wt, fine, min_area=0.0, merge=False)
    nd = mask_polygons(no_drive, wt, fine, min_area=0.0, merge=False)
    roi = box(*array_bounds(mask.shape[0], mask.shape[1], wt))
    outside = roi.buffer(1000.0, join_style="mitre").difference(roi)
    nd = MultiPolygon(list(nd.geoms) + [outside])  # parts only touch: no union needed
    dig = mask_polygons(mask == DIG, wt, tol, min_area=0.0)
    if not obstacles.is_empty and not dig.is_empty:
        near = [p for p in obstacles.geoms if p.intersects(dig)]
        if near:
            dig = shapely.make_valid(dig.difference(unary_union(near)))
    warnings: list[str] = []
    n_unknown = int((unknown & (mask == DIG)).sum())
    if n_unknown:
        warnings.append(f"{n_unknown * res * res:.1f} m² of the dig area has no elevation data; it is planned as dug but no base pose stands on it")
    parts = []
    for p in shapely.get_parts(dig):
        if not isinstance(p, Polygon) or p.is_empty:
            continue
        if p.area < min_area:
            warnings.append(f"dropped a dig area of {p.area:.2f} m² (< {min_area:g} m²) at ({p.centroid.x:.1f}, {p.centroid.y:.1f})")
            continue
        parts.append(p)
    dump = mask_polygons(full_mask == DUMP, site.transform, tol, min_area=0.0)
    share = float(unknown.mean()) if unknown.size else 0.0
    return SiteRegions(MultiPolygon(parts), _or_none(dump), _or_none(obstacles), _or_none(nd), warnings, share)


def dig_areas(dig: BaseGeometry, obstacles: BaseGeometry | None = None, min_area: float = 0.0) -> list[Polygon]:
    """Connected dig polygons (obstacles removed), largest first."""
    g = clean(dig)  # 1 mm grid: later overlays of rotated cells stay noded
    if obstacles is not None and not obstacles.is_empty:
        g = robust(shapely.difference, g, obstacles)
    g = shapely.make_valid(g)
    parts = [p for p in shapely.get_parts(g) if isinstance(p, Polygon) and p.area > max(min_area, 1e-9)]
    parts.sort(key=lambda p: -p.area)
    return parts


__all__ = ["SiteRegions", "dig_areas", "mask_polygons", "regions_from_grid"]
