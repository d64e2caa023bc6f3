"""Merging the site features on the terrain grid: mask, targets, occupancy, dump distance.

Polygons are rasterised with ``rasterio.features.rasterize`` (``all_touched=False``:
a cell belongs to a polygon when its centre is inside), painted in the precedence
of :data:`sitemap.layers.roles.PRECEDENCE`. Two things are measured exactly at
cell centres with shapely instead, because a rasterised buffer only approximates
its round joins: the boundary band (centres within ``boundary_width`` of a dig
area, outside it) and fences (centres within ``fence_width / 2`` of the line,
plus every cell the line touches, so a fence never has gaps on a coarse grid).
A polygon smaller than a cell, which would otherwise vanish, takes the cells it
touches.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import shapely
from rasterio.features import rasterize
from scipy.ndimage import distance_transform_edt
from shapely.geometry import box

from sitemap.grid import SiteGrid
from sitemap.layers.config import LayersConfig
from sitemap.layers.features import Resolved, SiteFeature
from sitemap.layers.roles import BOUNDARY_OVERRIDES, ROLE_CODE, MaskCode, Role
from sitemap.layers.targets import target_heights
from sitemap.layers.volumes import cut_volume, fill_capacity

MASK_CODE_TEXT = "0 outside, 1 dig, 2 permanent dump, 3 neutral, 4 no-go, 5 boundary, 6 no-dump"
BAND_TEXT = {
    "elevation": "today's surface, m WGS84 ellipsoidal (copied from terrain.tif)",
    "target_elevation": "height to dig down to, m WGS84 ellipsoidal; equals elevation outside dig areas",
    "excavation_mask": MASK_CODE_TEXT,
    "occupancy": "1 occupied (not traversable, no data, no-go or obstacle), 0 free",
    "dig_area": "1 dig cell: drivable today, not once dug",
    "dig_id": "number of the dig placemark a dig cell belongs to (tag dig_names: number -> name), 0 elsewhere",
    "dump_sdf": "signed distance to the permanent dump area, m, negative inside; +inf when there is none",
}


@dataclass
class Merged:
    site: SiteGrid
    dig: list[dict] = field(default_factory=list)
    dump: list[dict] = field(default_factory=list)
    totals: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def cells_of(feature: SiteFeature, grid: SiteGrid, cfg: LayersConfig, warnings: list[str] | None = None) -> np.ndarray:
    """Boolean cells of one feature (fences buffered to ``cfg.fence_width``)."""
    if feature.is_line:
        return _within(feature.geometry, grid, cfg.fence_width / 2.0) | _raster(feature.geometry, grid, all_touched=True)
    cells = _raster(feature.geometry, grid, all_touched=False)
    if not cells.any():
        cells = _raster(feature.geometry, grid, all_touched=True)
        if warnings is not None:
            warnings.append(f"{feature.label}: smaller than a cell; takes the {int(cells.sum())} cell(s) it touches")
    return cells


@dataclass
class MaskProduct:
    """The excavation mask and the cells of every feature (flat indices)."""

    mask: np.ndarray  # uint8 MaskCode per cell
    cells: list[np.ndarray]  # flat cell indices of each feature


@dataclass
class TargetsProduct:
    """The target height of every dig cell and what each dig polygon holds."""

    target_elevation: np.ndarray  # float64; today's elevation outside the dig cells
    dig: list[dict] = field(default_factory=list)
    dig_id: np.ndarray | None = None  # uint16: the dig placemark whose target a cell takes (1-based), 0 elsewhere
    dig_names: dict[str, str] = field(default_factory=dict)  # dig_id (as text) -> placemark name
    warnings: list[str] = field(default_factory=list)


def paint_mask(grid: SiteGrid, resolved: Resolved, cfg: LayersConfig, warnings: list[str]) -> MaskProduct:
    """The mask, lowest precedence first: neutral, dump, no-dump, then the boundary band, dig, no-go."""
    feats = resolved.features
    # Flat cell indices a feature: memory grows with the features' areas, not their number.
    cells = [np.flatnonzero(cells_of(f, grid, cfg, warnings)) for f in feats]
    mask = np.zeros(grid.shape, dtype=np.uint8)
    by_code: dict[MaskCode, np.ndarray] = {}
    for f, c in zip(feats, cells):
        code = ROLE_CODE[f.role]
        by_code.setdefault(code, np.zeros(grid.shape, bool)).reshape(-1)[c] = True
    dig_any = by_code.get(MaskCode.DIG, np.zeros(grid.shape, bool))
    for code in (MaskCode.NEUTRAL, MaskCode.DUMP, MaskCode.NODUMP):
        if code in by_code:
            mask[by_code[code]] = code
    if dig_any.any() and cfg.boundary_width > 0:
        dig_union = shapely.union_all([f.geometry for f in feats if f.role is Role.DIG])
        band = _within(dig_union, grid, cfg.boundary_width, skip=dig_any)
        band &= np.isin(mask, [int(c) for c in BOUNDARY_OVERRIDES])
        mask[band] = MaskCode.BOUNDARY
    mask[dig_any] = MaskCode.DIG
    nogo = by_code.get(MaskCode.NOGO)
    if nogo is not None:
        mask[nogo] = MaskCode.NOGO
    return MaskProduct(mask, cells)


def dig_targets(terrain: SiteGrid, resolved: Resolved, painted: MaskProduct, elevation: np.ndarray, base: np.ndarray) -> TargetsProduct:
    """Target heights and cut volumes per dig polygon (the lower target where two overlap)."""
    grid = terrain
    flat_mask = painted.mask.reshape(-1)
    res_area = abs(grid.transform.a * grid.transform.e)
    map_box = box(*grid.bounds)
    target = np.full(grid.shape, np.inf)
    dig_count = np.zeros(grid.shape, np.int16)
    dig_id = np.zeros(grid.shape, np.uint16)  # which placemark a dig cell's target comes from (the lowest)
    to_lonlat = _to_lonlat(grid)
    out = TargetsProduct(elevation, dig_id=dig_id)
    dig_names = out.dig_names
    warnings = out.warnings
    for f, c in zip(resolved.features, painted.cells):
        if f.role is not Role.DIG:
            continue
        dig_count.reshape(-1)[c] += 1
        mine = c[flat_mask[c] == MaskCode.DIG]
        lost = int(np.count_nonzero(flat_mask[c] == MaskCode.NOGO))
        if lost:
            warnings.append(f"{f.label}: {lost} cell(s) overlap a no-go area or obstacle and are not dug")
        rows, cols = np.unravel_index(mine, grid.shape)
        x, y = grid.xy(rows, cols)
        t = target_heights(f.target, x, y, base[rows, cols], to_lonlat, resolved.geoid)  # type: ignore[arg-type]
        take = (dig_id[rows, cols] == 0) | (t < target[rows, cols])
        dig_names[str(len(dig_names) + 1)] = f.display_name
        dig_id[rows[take], cols[take]] = len(dig_names)
        target[rows, cols] = np.fmin(target[rows, cols], t)
        elev = elevation[rows, cols]
        no_data = int((~np.isfinite(elev) | ~np.isfinite(t)).sum())
        if no_data:
            warnings.append(f"{f.label}: {no_data} dig cell(s) have no terrain data; their volume is not counted")
        above = np.isfinite(t) & np.isfinite(base[rows, cols]) & (t > base[rows, cols])
        if above.any():
            warnings.append(
                f"{f.label}: target is above today's ground in {int(above.sum())} cell(s) (by up to "
                f"{float(np.max(t[above] - base[rows, cols][above])):.2f} m); nothing is dug there"
            )
        out.dig.append(
            {
                "name": f.label,
                "area_m2": round(float(f.geometry.intersection(map_box).area), 3),
                "cells": int(mine.size),
                "cell_area_m2": round(int(mine.size) * res_area, 3),
                "target": f.target.describe(),  # type: ignore[union-attr]
                "target_min_m": _round(np.nanmin(t)) if np.isfinite(t).any() else None,
                "target_max_m": _round(np.nanmax(t)) if np.isfinite(t).any() else None,
                "cut_volume_m3": round(cut_volume(elev, t, res_area), 3),
                "cells_above_ground": int(above.sum()),
            }
        )
    if (dig_count > 1).any():
        warnings.append(f"dig areas overlap in {int((dig_count > 1).sum())} cell(s); the lower target is used there")
    dig_cells = painted.mask == MaskCode.DIG
    target_elevation = np.where(dig_cells & np.isfinite(target), target, elevation)
    target_elevation[dig_cells & ~np.isfinite(elevation)] = np.nan
    out.target_elevation = target_elevation
    return out


def dump_areas(grid: SiteGrid, resolved: Resolved, painted: MaskProduct, cfg: LayersConfig) -> list[dict]:
    """Area and fill capacity of each dump and neutral (temporary dump) polygon."""
    res_area = abs(grid.transform.a * grid.transform.e)
    flat_mask = painted.mask.reshape(-1)
    out = []
    for f, c in zip(resolved.features, painted.cells):
        if f.role in (Role.DUMP, Role.NEUTRAL):
            n = int(np.count_nonzero(flat_mask[c] == ROLE_CODE[f.role]))
            out.append(
                {
                    "name": f.label,
                    "role": str(f.role),
                    "area_m2": round(n * res_area, 3),
                    "fill_capacity_m3": round(fill_capacity(n, res_area, cfg.pile_height), 3),
                }
            )
    return out


def summarise(grid: SiteGrid, mask: np.ndarray, elevation: np.ndarray, targets: TargetsProduct, cfg: LayersConfig) -> tuple[dict, list[str]]:
    """The report's totals (from the mask and the targets), and the warning when the cut exceeds the dump."""
    res_area = abs(grid.transform.a * grid.transform.e)
    dig_cells = mask == MaskCode.DIG
    n_dump, n_neutral = int((mask == MaskCode.DUMP).sum()), int((mask == MaskCode.NEUTRAL).sum())
    total_cut = cut_volume(elevation[dig_cells], targets.target_elevation[dig_cells], res_area)
    totals = {
        "cut_volume_m3": round(total_cut, 3),
        "dig_area_m2": round(int(dig_cells.sum()) * res_area, 3),
        "dump_area_m2": round(n_dump * res_area, 3),
        "dump_fill_capacity_m3": round(fill_capacity(n_dump, res_area, cfg.pile_height), 3),
        "neutral_area_m2": round(n_neutral * res_area, 3),
        "neutral_fill_capacity_m3": round(fill_capacity(n_neutral, res_area, cfg.pile_height), 3),
        "pile_height_m": cfg.pile_height,
        "mask_cells": {c.name.lower(): int((mask == c).sum()) for c in MaskCode},
    }
    warnings = []
    if total_cut > 0 and total_cut > totals["dump_fill_capacity_m3"]:
        warnings.append(
            f"cut volume {total_cut:.1f} m³ exceeds the permanent dump capacity "
            f"{totals['dump_fill_capacity_m3']:.1f} m³ at a pile height of {cfg.pile_height:g} m"
        )
    return totals, warnings


def site_bands(terrain: SiteGrid, mask: np.ndarray, targets: TargetsProduct, cfg: LayersConfig) -> SiteGrid:
    """site.tif's bands: elevation, targets, mask, occupancy, dig area, dump distance (+ ground, traversable)."""
    elevation = np.asarray(terrain["elevation"], dtype=np.float64)
    occupied = (mask == MaskCode.NOGO) | ~np.isfinite(elevation)
    if "traversable" in terrain:
        trav = np.asarray(terrain["traversable"], dtype=np.float64)
        occupied |= ~(trav >= cfg.traversable_threshold)  # NaN: unknown is not traversable
    site = terrain.like()
    site["elevation"] = terrain["elevation"]
    site["target_elevation"] = targets.target_elevation.astype(np.float32)
    site["excavation_mask"] = mask
    site["occupancy"] = occupied.astype(np.uint8)
    site["dig_area"] = (mask == MaskCode.DIG).astype(np.uint8)
    site["dump_sdf"] = signed_distance(mask == MaskCode.DUMP, terrain.resolution).astype(np.float32)
    site["dig_id"] = np.where(mask == MaskCode.DIG, targets.dig_id, 0).astype(np.uint16)
    for name in ("ground", "traversable"):
        if name in terrain:
            site[name] = terrain[name]
    site.tags.update({f"band_{k}": v for k, v in BAND_TEXT.items()})
    datum = terrain.tags.get("vertical_datum", "WGS84 ellipsoidal")  # a terrain without the tag predates it: ellipsoidal
    site.tags["vertical_datum"] = datum
    site.tags["height_units"] = "metre"
    site.tags["heights"] = "WGS84 ellipsoidal (EPSG:4979), m" if datum == "WGS84 ellipsoidal" else f"{datum} vertical datum (as terrain.tif), m"
    if datum != "WGS84 ellipsoidal":
        for name in ("elevation", "target_elevation"):
            site.tags[f"band_{name}"] = site.tags[f"band_{name}"].replace("m WGS84 ellipsoidal", f"m, {datum} vertical datum")
    site.units = {n: "m" for n in ("elevation", "target_elevation", "ground", "dump_sdf")}  # GDAL band units
    site.tags["dig_names"] = json.dumps(targets.dig_names, ensure_ascii=False)  # dig_id -> placemark name, for messages
    return site


def merge(terrain: SiteGrid, resolved: Resolved, cfg: LayersConfig) -> Merged:
    """The design's features on the terrain grid: mask, targets, volumes, site bands."""
    elevation = np.asarray(terrain["elevation"], dtype=np.float64)
    base = elevation
    if "ground" in terrain:  # bare earth where known: a depth is measured from the ground, not from a parked truck
        ground = np.asarray(terrain["ground"], dtype=np.float64)
        base = np.where(np.isfinite(ground), ground, elevation)
    warnings: list[str] = []
    painted = paint_mask(terrain, resolved, cfg, warnings)
    targets = dig_targets(terrain, resolved, painted, elevation, base)
    dump = dump_areas(terrain, resolved, painted, cfg)
    totals, cut_warnings = summarise(terrain, painted.mask, elevation, targets, cfg)
    site = site_bands(terrain, painted.mask, targets, cfg)
    return Merged(site, targets.dig, dump, totals, warnings + targets.warnings + cut_warnings)


def signed_distance(inside: np.ndarray, resolution: float) -> np.ndarray:
    """Signed distance (m) from cell centres to the edge of ``inside``: negative inside, +inf if empty.

    The Euclidean distance transform measures centre to centre; the edge lies half a
    cell beyond the last inside centre, so half a cell is taken off both sides.
    """
    if not inside.any():
        return np.full(inside.shape, np.inf)
    if inside.all():
        return -distance_transform_edt(np.pad(inside, 1, constant_values=False), sampling=resolution)[1:-1, 1:-1] + resolution / 2
    outside_d = distance_transform_edt(~inside, sampling=resolution)
    inside_d = distance_transform_edt(inside, sampling=resolution)
    return np.where(inside, -(inside_d - resolution / 2), outside_d - resolution / 2)


# -- helpers ----------------------------------------------------------------------------
def _raster(geom, grid: SiteGrid, all_touched: bool) -> np.ndarray:
    return rasterize([(geom, 1)], out_shape=grid.shape, transform=grid.transform, fill=0, all_touched=all_touched, dtype="uint8").astype(bool)


def _within(geom, grid: SiteGrid, distance: float, skip: np.ndarray | None = None) -> np.ndarray:
    """Cells whose centre lies within ``distance`` of ``geom`` (exact, via shapely), except ``skip``."""
    candidates = _raster(geom.buffer(distance + grid.resolution), grid, all_touched=True)
    if skip is not None:
        candidates &= ~skip  # e.g. the dig cells themselves: only the band around them is asked
    rows, cols = np.nonzero(candidates)
    x, y = grid.xy(rows, cols)
    shapely.prepare(geom)
    hit = shapely.dwithin(geom, shapely.points(x, y), distance)
    out = np.zeros(grid.shape, bool)
    out[rows[hit], cols[hit]] = True
    return out


def _to_lonlat(grid: SiteGrid):
    from sitemap.georef import transformer

    t = transformer(grid.crs.to_wkt(), "EPSG:4326")
    return lambda x, y: t.transform(x, y)


def _round(v: float) -> float:
    return round(float(v), 4)
