"""Step 0 of rasterize: the cloud's header and CRS records, the grid CRS, the point
transform, the resolution and the grid the header implies, checked before anything
is allocated."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pyproj import CRS

from sitemap.errors import SitemapError
from sitemap.raster.config import RasterConfig
from sitemap.raster.crs import Units, crs_units
from sitemap.raster.gridcrs import Heights, area_of_use_warnings, choose_grid_crs
from sitemap.raster.reproject import Reprojector
from sitemap.raster.source import CloudSource, open_cloud


@dataclass
class RasterInput:
    """Step 0: the cloud's header and CRS records, the grid CRS, the point transform and the
    grid the header implies (checked before anything is allocated)."""

    source: CloudSource
    src_crs: CRS
    grid_crs: CRS
    crs_reason: str
    heights: Heights
    units: Units
    res: float  # grid resolution in grid CRS units (metres)
    reproject: Reprojector
    resolution_reason: str = "the resolution parameter"
    estimate: dict[str, float] = field(default_factory=dict)  # from the header: extent, cells, points a cell
    warnings: list[str] = field(default_factory=list)


# Heights outside this range (m, WGS84 ellipsoidal) are not on the Earth's surface:
# the Dead Sea shore is at about -430 m, Everest at 8 850 m.
EARTH_HEIGHTS_M = (-500.0, 9000.0)
NICE_STEPS = (1.0, 2.0, 2.5, 5.0)  # x 10^k: the resolutions "auto" picks from


def open_input(path: str | Path, cfg: RasterConfig, bounds: tuple[float, float, float, float] | None = None) -> tuple[RasterInput, RasterConfig]:
    """Read the header and CRS records, choose the grid CRS and the resolution, check the grid
    the header implies; SitemapError for a bad file or parameter. Returns the config with a
    numeric resolution (``auto`` resolved)."""
    source = open_cloud(path)
    if source.point_count == 0:
        raise SitemapError("contains no points", source.path)
    if bounds is not None:
        xmin, ymin, xmax, ymax = bounds
        if not (xmax > xmin and ymax > ymin):
            raise SitemapError(f"bounds: need xmin < xmax and ymin < ymax, got {bounds}", param="bounds")
    src_crs, grid_crs, crs_reason, heights = choose_grid_crs(source, cfg.crs, cfg.vertical_crs)
    try:
        reproject = Reprojector(src_crs, grid_crs, cfg.transform_tolerance, heights.z_to_m)
    except SitemapError as exc:  # the vertical datum cannot be converted: name the file
        raise SitemapError(exc.problem, source.path, param=exc.param) from None
    units = crs_units(grid_crs)
    inp = RasterInput(source, src_crs, grid_crs, crs_reason, heights, units, 0.0, reproject, warnings=area_of_use_warnings(source, src_crs, grid_crs))
    extent, h = _header_extent(inp, bounds)
    if not (EARTH_HEIGHTS_M[0] <= h <= EARTH_HEIGHTS_M[1]):
        raise SitemapError(
            f"heights about {h:.0f} m ({heights.datum}) after conversion from '{src_crs.name}': not on the Earth "
            f"({EARTH_HEIGHTS_M[0]:g}..{EARTH_HEIGHTS_M[1]:g} m); is the crs right?",
            source.path,
            param="crs",
        )
    cfg = choose_resolution(inp, cfg, extent)
    inp.res = cfg.resolution / units.horizontal_m  # type: ignore[operator]
    return inp, cfg


def _header_extent(inp: RasterInput, bounds: tuple[float, float, float, float] | None) -> tuple[tuple[float, float, float, float], float]:
    """The header's bounding box in the grid CRS (its 8 corners transformed), cropped to
    ``bounds``, and the height of its centre."""
    lo, hi = inp.source.mins, inp.source.maxs
    corners = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)] + [list((lo + hi) / 2)])
    x, y, z = inp.reproject(corners[:, 0].copy(), corners[:, 1].copy(), corners[:, 2].copy())
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.isfinite(z[-1])):
        raise SitemapError(f"header bounds do not transform to the grid CRS '{inp.grid_crs.name}'; is the crs right?", inp.source.path, param="crs")
    box = (float(x.min()), float(y.min()), float(x.max()), float(y.max()))
    if bounds is not None:
        box = (max(box[0], bounds[0]), max(box[1], bounds[1]), min(box[2], bounds[2]), min(box[3], bounds[3]))
        box = (box[0], box[1], max(box[0], box[2]), max(box[1], box[3]))
    return box, float(z[-1])


def _cells(extent: tuple[float, float, float, float], res: float) -> int:
    return max(1, math.ceil((extent[2] - extent[0]) / res)) * max(1, math.ceil((extent[3] - extent[1]) / res))


def auto_resolution(extent: tuple[float, float, float, float], points: int, per_cell: float, max_cells: int) -> float:
    """The 1-2-2.5-5 resolution (m) nearest, in log scale, to ``per_cell`` points a cell over
    ``extent``, coarsened until the grid has at most ``max_cells`` cells."""
    area = max((extent[2] - extent[0]) * (extent[3] - extent[1]), 1e-6)
    raw = math.sqrt(area * per_cell / max(points, 1))
    nice = sorted(s * 10.0**k for k in range(-3, 6) for s in NICE_STEPS)
    res = min(nice, key=lambda r: abs(math.log(r / raw)))
    while _cells(extent, res) > max_cells:
        res = next(r for r in nice if r > res)
    return res


def choose_resolution(inp: RasterInput, cfg: RasterConfig, extent: tuple[float, float, float, float]) -> RasterConfig:
    """``cfg`` with ``auto`` resolved; SitemapError (in well under a second, nothing allocated)
    when the grid is larger than ``max_cells`` or sparser than ``min_points_per_cell``."""
    n = inp.source.point_count
    suggested = auto_resolution(extent, n, cfg.auto_points_per_cell, cfg.max_cells)
    if cfg.resolution == "auto":
        cfg = cfg.model_copy(update={"resolution": suggested})
        inp.resolution_reason = f"auto: about {cfg.auto_points_per_cell:g} points a cell over the header's extent"
    res = float(cfg.resolution)  # type: ignore[arg-type]
    cells = _cells(extent, res)
    density = n / cells
    w, h = extent[2] - extent[0], extent[3] - extent[1]
    inp.estimate = {"extent_m": [w, h], "cells": cells, "points_per_cell": density, "suggested_resolution_m": suggested}
    if cells > cfg.max_cells or density < cfg.min_points_per_cell:
        why = f"more than max_cells {cfg.max_cells:,}" if cells > cfg.max_cells else f"fewer than min_points_per_cell {cfg.min_points_per_cell:g}"
        raise SitemapError(
            f"a {res:g} m grid over the header's {w:,.0f} x {h:,.0f} m extent is {cells:,} cells for {n:,} points "
            f"({density:.3g} points a cell, {why}); set resolution to {suggested:g} (about "
            f"{n / _cells(extent, suggested):.2g} points a cell) or to auto",
            inp.source.path,
            param="resolution",
        )
    return cfg
