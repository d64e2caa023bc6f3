"""The occupancy map of one leg: what the footprint may not overlap, on one north-up grid.

Two layers, checked with two footprints (``planning.workspace.footprint_half_extents``):

* ``blocked`` - obstacles and no-go (mask code 4, ``occupancy``), ground the machine
  cannot drive (``traversable`` = 0, no elevation data), the boundary band (code 5),
  dump areas (code 2) unless ``drive_on_dump``, and everything off the map. Checked
  with the footprint *and* its safety margin.
* ``dug`` - the ground dug so far, eroded by ``dug_tolerance_m``. Checked with the
  footprint without margin: the global planner's stands stand on the pit's crest
  (their margin overhangs it), and so must the path's first and last states.

The vector forms (``blocked_geom``, ``dug_geom``, ``extent``) are kept for the
independent shapely re-check (:mod:`planning.navigation.check`); ``blocked_exact``
(obstacles and beyond the extent) for the checker's exact test near them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from affine import Affine
from rasterio import features
from scipy import ndimage
from shapely.geometry import Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from sitemap.errors import SitemapError

# excavation_mask codes (README "Design polygons")
DUMP, NOGO, BOUNDARY = 2, 4, 5


@dataclass
class NavigationMap:
    """Grid layers of one leg. ``transform`` maps (col, row) to CRS (x, y), north up."""

    transform: Affine
    shape: tuple[int, int]
    blocked: np.ndarray  # bool (rows, cols)
    dug: np.ndarray  # bool (rows, cols): cells touching the eroded dug region
    extent: Polygon  # where the map is (the footprint with margin must stay inside)
    blocked_geom: BaseGeometry | None = None  # vector form of `blocked` inside the extent (re-check)
    dug_geom: BaseGeometry | None = None  # the dug region itself (not eroded)
    dug_tolerance_m: float = 0.0
    dug_core: BaseGeometry | None = None  # dug_geom eroded by dug_tolerance_m: what a footprint may not overlap
    # Everything the `blocked` raster marks, as polygons (obstacles and beyond the extent),
    # when the map was rasterised from them: the checker tests footprints near it exactly,
    # so a stand flush against a building is not blocked by the cells the wall touches.
    blocked_exact: BaseGeometry | None = None
    _edt: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def resolution(self) -> float:
        return float(self.transform.a)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        rows, cols = self.shape
        t = self.transform
        return (t.c, t.f + t.e * rows, t.c + t.a * cols, t.f)

    # -- derived rasters (lazy, cached) --------------------------------------------------
    def edt(self, layer: str) -> np.ndarray:
        """Distance (m) from each cell centre to the nearest centre of a ``layer`` cell
        (for ``blocked``, cells beyond the grid count as blocked)."""
        if layer not in self._edt:
            m = getattr(self, layer)
            res = self.resolution
            if layer == "blocked" and not m.any():
                # Nothing inside: the distance to the cells just beyond the grid's edge.
                rows, cols = self.shape
                r = np.arange(rows, dtype=np.float64)
                c = np.arange(cols, dtype=np.float64)
                d = np.minimum.outer(np.minimum(r + 1, rows - r), np.minimum(c + 1, cols - c)) * res
            elif layer == "blocked":
                d = ndimage.distance_transform_edt(~np.pad(m, 1, constant_values=True), sampling=res)[1:-1, 1:-1]
            else:
                d = ndimage.distance_transform_edt(~m, sampling=res) if m.any() else np.full(self.shape, np.inf)
            self._edt[layer] = d
        return self._edt[layer]

    def sdf_dug(self) -> np.ndarray:
        """Distance (m) to the dug cells, +inf if none. Clipped at 0 inside them: a valid
        footprint overlaps dug cells by at most the tolerance, so the negative side is
        never needed and costs a second distance transform."""
        return self.edt("dug")

    def with_dug(self, dug: BaseGeometry | None, tolerance_m: float) -> NavigationMap:
        """This map with ``dug`` (a polygon in the map's CRS) as the dug ground of the leg."""
        t = max(float(tolerance_m), self.resolution * math.sqrt(2.0) * 1.01)
        mask = np.zeros(self.shape, dtype=bool)
        core = None
        if dug is not None and not dug.is_empty:
            core = dug.buffer(-t)
            if not core.is_empty:
                # all_touched: every cell the eroded region touches, so the raster check is conservative
                mask = features.rasterize([(core, 1)], out_shape=self.shape, transform=self.transform, all_touched=True, dtype="uint8").astype(bool)
        else:
            dug = None
        return replace(self, dug=mask, dug_geom=dug, dug_core=core, dug_tolerance_m=t, _edt={k: v for k, v in self._edt.items() if k == "blocked"})

    def crop(self, bounds: tuple[float, float, float, float]) -> NavigationMap:
        """The part of the map inside ``bounds`` (whole cells; at least one). A leg's
        checks and distance transforms then cost what its neighbourhood costs, not the site."""
        t = self.transform
        rows, cols = self.shape
        x0, y0, x1, y1 = bounds
        c0 = min(max(int(math.floor((x0 - t.c) / t.a)), 0), cols - 1)
        c1 = max(min(int(math.ceil((x1 - t.c) / t.a)), cols), c0 + 1)
        r0 = min(max(int(math.floor((y1 - t.f) / t.e)), 0), rows - 1)
        r1 = max(min(int(math.ceil((y0 - t.f) / t.e)), rows), r0 + 1)
        tr = t @ Affine.translation(c0, r0)
        ext = self.extent.intersection(box(tr.c, tr.f + t.e * (r1 - r0), tr.c + t.a * (c1 - c0), tr.f))
        return replace(
            self,
            transform=tr,
            shape=(r1 - r0, c1 - c0),
            blocked=self.blocked[r0:r1, c0:c1],
            dug=self.dug[r0:r1, c0:c1],
            extent=ext,
            _edt={},
        )

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        t = self.transform
        return int(math.floor((y - t.f) / t.e)), int(math.floor((x - t.c) / t.a))


def _grid_bool(grid, name: str, default: bool) -> np.ndarray:
    if name not in grid:
        return np.full(grid.shape, default)
    return np.nan_to_num(np.asarray(grid[name], dtype=np.float64), nan=0.0) > 0


def map_from_site_grid(grid, drive_on_dump: bool = False, block_boundary: bool = True, bridge_gaps_m: float = 0.0) -> NavigationMap:
    """The static layers of a ``site.tif`` grid (:class:`sitemap.grid.SiteGrid`).

    ``bridge_gaps_m``: scan shadows (no elevation) enclosed by drivable ground within
    this radius are drivable, as the global planner's stands may stand over them
    (``PlannerConfig.bridge_scan_gaps_m``).
    """
    if "excavation_mask" not in grid:
        raise SitemapError("site grid has no band 'excavation_mask'; run `sitemap layers` to make it")
    mask = np.nan_to_num(np.asarray(grid["excavation_mask"], dtype=np.float64), nan=0.0).astype(np.int64)
    known = np.isfinite(np.asarray(grid["elevation"], dtype=np.float64)) if "elevation" in grid else np.ones(grid.shape, dtype=bool)
    trav = _grid_bool(grid, "traversable", True)
    occ = _grid_bool(grid, "occupancy", False)
    unknown = ~known
    k = int(round(bridge_gaps_m / float(grid.transform.a)))
    if k > 0 and unknown.any():
        yy, xx = np.ogrid[-k : k + 1, -k : k + 1]
        drivable = known & trav & ~occ & (mask != NOGO)
        unknown &= ~ndimage.binary_closing(drivable, structure=xx * xx + yy * yy <= k * k, border_value=1)
    blocked = (mask == NOGO) | (occ & known) | unknown | (known & ~trav)
    if block_boundary:
        blocked |= mask == BOUNDARY
    if not drive_on_dump:
        blocked |= mask == DUMP
    extent = box(*grid.bounds)
    # No vector form: the re-check tests footprints against the blocked cells themselves.
    return NavigationMap(grid.transform, tuple(grid.shape), blocked, np.zeros(grid.shape, dtype=bool), extent, None)


def map_from_geometry(
    bounds: tuple[float, float, float, float],
    resolution: float,
    obstacles: BaseGeometry | None = None,
    extent: Polygon | None = None,
) -> NavigationMap:
    """A map rasterised from polygons (benchmark sites): obstacles and everything outside
    ``extent`` (default: ``bounds``) blocked, every cell they touch."""
    x0, y0, x1, y1 = bounds
    x0 = math.floor(x0 / resolution) * resolution
    y1 = math.ceil(y1 / resolution) * resolution
    cols = int(math.ceil((x1 - x0) / resolution))
    rows = int(math.ceil((y1 - y0) / resolution))
    transform = Affine(resolution, 0.0, x0, 0.0, -resolution, y1)
    grid_box = box(x0, y1 - rows * resolution, x0 + cols * resolution, y1)
    ext = grid_box if extent is None else extent.intersection(grid_box)
    shapes = []
    if obstacles is not None and not obstacles.is_empty:
        shapes.append((obstacles, 1))
    outside = grid_box.buffer(resolution, join_style="mitre").difference(ext)
    if not outside.is_empty:
        shapes.append((outside, 1))
    exact = unary_union([g for g, _ in shapes]) if shapes else None
    blocked = np.zeros((rows, cols), dtype=bool)
    if shapes:
        blocked = features.rasterize(shapes, out_shape=(rows, cols), transform=transform, all_touched=True, dtype="uint8").astype(bool)
    geom = obstacles.intersection(ext) if obstacles is not None and not obstacles.is_empty else None
    return NavigationMap(
        transform,
        (rows, cols),
        blocked,
        np.zeros((rows, cols), dtype=bool),
        ext,
        geom if geom is not None and not geom.is_empty else None,
        blocked_exact=exact,
    )
