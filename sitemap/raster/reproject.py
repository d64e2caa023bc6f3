"""Source CRS -> grid CRS for many points (pyproj), heights in metres.

A datum whose geoid grid is missing is refused rather than passed through PROJ's
"ballpark" (heights unchanged). Geocentric input (the stage's own map.laz) goes
through the checked approximation of :mod:`sitemap.raster.approx` by default.
Imports only NumPy and pyproj: the reading worker processes use it.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
from pyproj import CRS, Transformer

from sitemap.errors import SitemapError
from sitemap.raster.crs import crs_units

APPROX_CUBE_M = 16.0  # lattice of the approximate transform (a power of two: exact cube offsets)


def use_system_proj_data() -> None:
    """Add the system PROJ data directory (Debian proj-data's geoid grids) to pyproj's search
    path: pyproj's wheel ships without the grids, and PROJ then silently falls back to a
    "ballpark" vertical transformation (heights unchanged)."""
    import os

    import pyproj

    from sitemap.layers.geoid import SYSTEM_PROJ_DIR

    if Path(SYSTEM_PROJ_DIR).is_dir() and SYSTEM_PROJ_DIR not in pyproj.datadir.get_data_dir().split(os.pathsep):
        pyproj.datadir.append_data_dir(SYSTEM_PROJ_DIR)


def _wgs84_like(crs: CRS) -> bool:
    """The CRS's ellipsoid is WGS 84 or GRS 1980 (0.1 mm apart in height)."""
    e = crs.ellipsoid
    return e is not None and abs(e.semi_major_metre - 6378137.0) < 1e-3 and abs(e.inverse_flattening - 298.2572) < 1e-3


def vertical_operation(src: CRS, dst: CRS, path: Path | str | None = None) -> tuple[int, Transformer]:
    """The first PROJ operation src -> dst that converts heights with grids at hand, as (its
    index in the TransformerGroup, the transformer); SitemapError naming the vertical datum
    and the missing grids when PROJ would only offer its ballpark (heights unchanged)."""
    import warnings

    from pyproj.transformer import TransformerGroup

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "best transformation is not available": decided below
        group = TransformerGroup(src, dst, always_xy=True)
    for i, t in enumerate(group.transformers):
        if "ballpark vertical" in t.description.lower():
            continue
        if all(g.available for op in t.operations for g in op.grids):
            return i, t
    vname = src.sub_crs_list[1].name if src.is_compound else src.name
    missing = sorted({g.short_name for op in group.unavailable_operations for g in op.grids if not g.available})
    need = f"needs grid {', '.join(missing[:3])}" if missing else "no transformation known to PROJ"
    raise SitemapError(
        f"heights are {vname}: PROJ cannot convert them to WGS84 ellipsoidal heights here ({need}; not in proj-data); "
        "set vertical_crs to a datum it can convert (EPSG:5773 EGM96 height) or to 'ellipsoidal'",
        path,
        param="vertical_crs",
    )


class Reprojector:
    """Source CRS -> grid CRS for N points, heights in metres.

    One pyproj Transformer per thread (they are not thread-safe). 3-D transforms for
    geocentric, geographic-3D and compound sources make z the WGS84 ellipsoidal height
    (a grid CRS on another ellipsoid goes through EPSG:4979 first); for a 2-D source z
    keeps its datum and is only rescaled by ``z_to_m`` (default: the source's unit per
    the grid's). ``tolerance_m`` > 0: :meth:`in_place` on geocentric input uses the
    checked approximation of :mod:`sitemap.raster.approx` (the call form stays exact).
    """

    def __init__(self, src: CRS, grid: CRS, tolerance_m: float = 0.0, z_to_m: float | None = None) -> None:
        use_system_proj_data()
        self.src, self.grid = src, grid
        self.three_d = src.is_geocentric or src.is_compound or (len(src.axis_info) == 3 and not grid.is_compound)
        self.two_step = self.three_d and not _wgs84_like(grid)
        self.dst = grid.to_3d() if self.three_d and not self.two_step and not grid.is_compound and len(grid.axis_info) == 2 else grid
        if self.three_d:
            self.z_scale = 1.0
        elif z_to_m is not None:
            self.z_scale = z_to_m / crs_units(grid).vertical_m
        else:
            src_v = 1.0 if src.is_geographic else crs_units(src).vertical_m
            self.z_scale = src_v / crs_units(grid).vertical_m
        self.identity = src == grid and self.z_scale == 1.0
        self._local = threading.local()
        # Operation index in PROJ's candidates for a compound source (checked once: the grids exist).
        self._op = vertical_operation(src, CRS.from_epsg(4979) if self.two_step else self.dst)[0] if src.is_compound else None
        # GDAL-style approximation (sitemap.raster.approx) for geocentric input, the
        # stage's own map.laz: 16 m cubes in ECEF metres, checked to the tolerance.
        self.tolerance = tolerance_m / crs_units(grid).vertical_m if tolerance_m > 0 and src.is_geocentric and not self.identity else 0.0

    @property
    def approximate(self) -> bool:
        return self.tolerance > 0

    @property
    def grids(self) -> list[str]:
        """The grid files the transformation uses (e.g. the geoid model)."""
        if self.identity:
            return []
        return sorted({g.full_name or g.short_name for op in self._transformer().operations for g in op.grids if g.available})

    @property
    def description(self) -> str:
        if self.identity:
            return "none (points already in the grid CRS)"
        text = self._transformer().description
        if self.two_step:
            text += f"; then {self._horizontal_step().description}"
        if self.approximate:
            text += (
                f"; interpolated linearly (an affine map per {APPROX_CUBE_M:g} m cube of control points), checked against it at each cube's "
                f"corners and centre to {self.tolerance:g} {crs_units(self.grid).vertical_name} per cube (exact where exceeded)"
            )
        return text

    def _approx(self):
        a = getattr(self._local, "approx", None)
        if a is None:
            from sitemap.raster.approx import ApproxTransform

            a = self._local.approx = ApproxTransform(self._exact, (APPROX_CUBE_M,) * 3, self.tolerance)
        return a

    def _exact(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        gx, gy, gz = self._transformer().transform(x, y, z)
        if self.two_step:
            gx, gy = self._horizontal_step().transform(gx, gy)
        return np.asarray(gx, np.float64), np.asarray(gy, np.float64), np.asarray(gz, np.float64)

    def approx_stats(self):
        """The approximation's counters of this thread (None on the exact path)."""
        return getattr(self._local, "approx", None).stats if self.approximate and getattr(self._local, "approx", None) is not None else None

    def _transformer(self) -> Transformer:
        t = getattr(self._local, "t", None)
        if t is None:
            dst = CRS.from_epsg(4979) if self.two_step else self.dst
            if self._op is not None:
                import warnings

                from pyproj.transformer import TransformerGroup

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    t = TransformerGroup(self.src, dst, always_xy=True).transformers[self._op]
            else:
                t = Transformer.from_crs(self.src, dst, always_xy=True)
            self._local.t = t
        return t

    def _horizontal_step(self) -> Transformer:
        t = getattr(self._local, "h", None)
        if t is None:
            t = self._local.h = Transformer.from_crs(CRS.from_epsg(4326), self.grid, always_xy=True)
        return t

    def __call__(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.identity:
            return x, y, z
        if self.three_d:
            return self._exact(np.asarray(x, np.float64), np.asarray(y, np.float64), np.asarray(z, np.float64))
        gx, gy = self._transformer().transform(x, y)
        gz = z * self.z_scale if self.z_scale != 1.0 else z
        return np.asarray(gx, np.float64), np.asarray(gy, np.float64), np.asarray(gz, np.float64)

    def in_place(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like calling it, but overwrites the (float64, contiguous) inputs instead of allocating."""
        if self.identity:
            return x, y, z
        if self.approximate:
            return self._approx()(x, y, z)
        if self.three_d:
            self._transformer().transform(x, y, z, inplace=True)
            if self.two_step:
                self._horizontal_step().transform(x, y, inplace=True)
        else:
            if not (self.src == self.grid):
                self._transformer().transform(x, y, inplace=True)
            if self.z_scale != 1.0:
                z *= self.z_scale
        return x, y, z
