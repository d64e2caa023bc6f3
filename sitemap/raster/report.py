"""rasterize_report.json's content, from the products of the stage's steps."""

from __future__ import annotations

from typing import Any

import numpy as np

from sitemap.grid import SiteGrid
from sitemap.raster import fill, readpass
from sitemap.raster.config import RasterConfig
from sitemap.raster.gridcrs import Heights
from sitemap.raster.inputs import RasterInput
from sitemap.raster.reproject import APPROX_CUBE_M
from sitemap.raster.tasks import BandsProduct


def build_report(
    inp: RasterInput, cfg: RasterConfig, spill: readpass.ReadSummary, bands: BandsProduct, grid: SiteGrid, run: dict[str, Any], timings: dict[str, float]
) -> dict[str, Any]:
    """rasterize_report.json's content (the CLI adds outputs and write timings)."""
    rows, cols = grid.shape
    report: dict[str, Any] = {
        "input": str(inp.source.path),
        "input_points": inp.source.point_count,
        "las_version": inp.source.version,
        "point_format": inp.source.point_format,
        "source_crs": {"name": inp.src_crs.name, "epsg": inp.src_crs.to_epsg(), "record": inp.source.crs_record},
        "crs": _crs_report(inp, cfg, grid, spill),
        "resolution": {"metres": cfg.resolution, "crs_units": inp.res, "chosen_by": inp.resolution_reason, "header_estimate": inp.estimate},
        "extent": dict(zip(("xmin", "ymin", "xmax", "ymax"), grid.bounds)),
        "shape": {"rows": rows, "cols": cols},
        "cells": rows * cols,
        "points": {
            "read": spill.read,
            "used": spill.points - bands.strays,
            "strays_rejected": bands.strays,
            "outside_bounds": spill.outside,
            "non_finite": spill.non_finite,
            "height_out_of_range": spill.height_out_of_range,
        },
        "coverage": _coverage_report(grid, bands),
        "unfilled_gaps": fill.gaps(np.isfinite(grid["elevation"]), cfg.resolution),
        "height_range": {n: _range(grid[n]) for n in ("elevation", "ground")},
        "tiles": {"cells": cfg.tile_cells, "halo_cells": run["halo_cells"], "with_points": len(bands.tiles_with_points), "computed": len(bands.tiles_computed)},
        "chunks": spill.chunks,
        "chunk_points": cfg.chunk_points,
        "read_parts": spill.parts,
        "workers": run["workers"],
        "scheduler": run["scheduler"],
        "notes": list(inp.source.notes),
        "warnings": list(inp.warnings),
        "timings": timings,
    }
    return report


def _crs_report(inp: RasterInput, cfg: RasterConfig, grid: SiteGrid, spill: readpass.ReadSummary) -> dict[str, Any]:
    units, reproject = inp.units, inp.reproject
    approx = None
    if reproject.approximate:
        approx = {
            "tolerance_m": cfg.transform_tolerance,
            "cube_m": APPROX_CUBE_M,
            "points": spill.approx_points,
            "exact_fallback_points": spill.approx_exact_points,
            "cubes": spill.approx_cubes,
            "cubes_failed": spill.approx_cubes_failed,
            "max_check_error_m": spill.approx_max_check_error * units.vertical_m,
        }
    return {
        "name": grid.crs.name,
        "epsg": grid.crs.to_epsg(),
        "wkt": grid.crs.to_wkt(),
        "chosen_by": inp.crs_reason,
        "units": {"horizontal": units.horizontal_name, "vertical": units.vertical_name, "metres_per_unit": units.horizontal_m},
        "heights": heights_text(inp.heights),
        "vertical": {"datum": inp.heights.datum, "source": inp.heights.source, "record": inp.heights.record, "grids": reproject.grids},
        "reprojected": not reproject.identity,
        "transform": reproject.description,
        "approximate_transform": approx,
    }


def heights_text(h: Heights) -> str:
    """What terrain.tif's heights are, as its ``heights`` tag and the report say it."""
    if h.ellipsoidal:
        return f"WGS84 ellipsoidal (EPSG:4979), m; from {h.source}"
    return f"unknown vertical datum (the point cloud has no vertical CRS), m; {h.source}"


def _coverage_report(grid: SiteGrid, bands: BandsProduct) -> dict[str, Any]:
    n_cells = grid.shape[0] * grid.shape[1]
    covered = np.isfinite(grid["elevation"])
    measured = int((grid["count"] > 0).sum())
    filled = int(grid["filled"].sum())
    return {
        "measured_cells": measured,
        "measured_fraction": float(measured / n_cells),
        "covered_fraction": float(covered.sum() / n_cells),
        "filled_cells": filled,
        "filled_fraction": float(filled / n_cells),
        "traversable_fraction": float(grid["traversable"].sum() / n_cells),
        "object_cells": bands.objects,
        "objects_without_ground": bands.objects_without_ground,
        "lone_cells_dropped": bands.lone,
    }


def _range(a: np.ndarray) -> list[float] | None:
    return [float(np.nanmin(a)), float(np.nanmax(a))] if np.isfinite(a).any() else None
