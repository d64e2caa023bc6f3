"""The drawn placemark names behind the cells of site.tif, for messages about areas.

``sitemap layers`` writes band ``dig_id`` (the number of the dig placemark each dig
cell's target comes from) and tag ``dig_names`` (JSON, number -> name). The planner
numbers its own areas (connected dig regions, largest first); these helpers turn an
area's outline back into the names the user drew, so an error says "Graben Leitung"
and not "area 1".
"""

from __future__ import annotations

import json

import numpy as np
from rasterio.features import rasterize
from shapely.geometry.base import BaseGeometry

from sitemap.grid import SiteGrid


def dig_names(grid: SiteGrid) -> dict[int, str]:
    """dig_id -> placemark name from site.tif's tag (empty for a site.tif without it)."""
    try:
        raw = json.loads(grid.tags.get("dig_names") or "{}")
        return {int(k): str(v) for k, v in raw.items()}
    except (ValueError, AttributeError, TypeError):
        return {}


def names_under(grid: SiteGrid, polygon: BaseGeometry | None) -> list[str]:
    """Names of the dig placemarks whose cells lie under ``polygon`` (site CRS), most cells first."""
    names = dig_names(grid)
    if polygon is None or polygon.is_empty or not names or "dig_id" not in grid:
        return []
    inside = rasterize([(polygon, 1)], out_shape=grid.shape, transform=grid.transform, fill=0, all_touched=True, dtype="uint8").astype(bool)
    ids = np.asarray(grid["dig_id"])[inside]
    ids = ids[np.isfinite(ids)].astype(np.int64) if ids.dtype.kind == "f" else ids.astype(np.int64)
    found, counts = np.unique(ids[ids > 0], return_counts=True)
    return [names[int(i)] for i in found[np.argsort(-counts, kind="stable")] if int(i) in names]


def area_text(grid: SiteGrid, area_id: int, polygon: BaseGeometry | None) -> str:
    """``dig area "Graben Leitung"`` (or several names), else the planner's ``area N``."""
    names = names_under(grid, polygon)
    if not names:
        return f"area {area_id}"
    quoted = ", ".join(f'"{n}"' for n in names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return f"dig area {quoted}" if len(names) == 1 else f"dig areas {quoted} (one connected area)"
