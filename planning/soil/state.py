"""SoilState: the elevation grid the soil simulation changes (paper §III-C).

The state is the site grid's ``elevation`` (0.1 m cells) in float64, the design
surface ``target`` the scoops never cut below, and the thickness of loose (dumped)
soil on top of the in-situ ground, which is the only soil the angle-of-repose
relaxation may move.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from affine import Affine
from pyproj import CRS

from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid


@dataclass
class SoilState:
    """Elevation (m, NaN = no data), target surface and loose thickness on one grid.

    ``target`` NaN where the elevation is known means "do not dig here"; a state
    made without a target has ``-inf`` (only ``h_max`` limits a scoop).
    Functions of :mod:`planning.soil` change a state in place; :meth:`copy` first
    to simulate ahead.
    """

    grid: SiteGrid  # georeferencing only (crs, transform, shape); its layers are not touched
    elevation: np.ndarray
    target: np.ndarray
    loose: np.ndarray

    @classmethod
    def from_grid(cls, grid: SiteGrid, elevation: str = "elevation", target: str | None = "target_elevation") -> SoilState:
        """A state from a site grid's layers (``target=None`` or a missing layer: no design limit)."""
        h = np.array(grid[elevation], dtype=np.float64)
        if target is not None and target in grid:
            t = np.array(grid[target], dtype=np.float64)
        else:
            t = np.full(grid.shape, -np.inf)
        return cls(grid.like(), h, t, np.zeros(grid.shape))

    @classmethod
    def from_arrays(
        cls,
        elevation: np.ndarray,
        resolution: float = 0.1,
        origin: tuple[float, float] = (0.0, 0.0),
        target: np.ndarray | None = None,
        crs: str | CRS = "EPSG:2056",
    ) -> SoilState:
        """A state from arrays; ``origin`` is the (x, y) of the grid's top-left corner, rows run south."""
        h = np.array(elevation, dtype=np.float64)
        if h.ndim != 2:
            raise SitemapError(f"elevation must be a 2-D array, got shape {h.shape}")
        t = np.full(h.shape, -np.inf) if target is None else np.array(target, dtype=np.float64)
        if t.shape != h.shape:
            raise SitemapError(f"target shape {t.shape} differs from elevation shape {h.shape}")
        tr = Affine(resolution, 0.0, float(origin[0]), 0.0, -resolution, float(origin[1]))
        return cls(SiteGrid(CRS.from_user_input(crs), tr, h.shape), h, t, np.zeros(h.shape))

    @property
    def resolution(self) -> float:
        return self.grid.resolution

    @property
    def cell_area(self) -> float:
        return self.grid.resolution**2

    def copy(self) -> SoilState:
        return SoilState(self.grid, self.elevation.copy(), self.target.copy(), self.loose.copy())

    def volume(self, datum: float = 0.0, mask: np.ndarray | None = None) -> float:
        """Soil above ``datum`` (m3) over the known cells (or ``mask``); differences of two
        calls with one datum give moved volumes."""
        h = self.elevation if mask is None else self.elevation[mask]
        ok = np.isfinite(h)
        return float(np.sum(h[ok] - datum) * self.cell_area)

    def cut_remaining(self, mask: np.ndarray | None = None) -> float:
        """Soil still above the target (m3): sum of max(0, elevation - target) x cell area."""
        with np.errstate(invalid="ignore"):
            d = np.where(np.isfinite(self.elevation) & np.isfinite(self.target), self.elevation - self.target, 0.0)
        d = np.maximum(d, 0.0)
        return float((d if mask is None else d[mask]).sum() * self.cell_area)

    def to_grid(self) -> SiteGrid:
        """The state as grid layers ``elevation``, ``target_elevation`` and ``loose_thickness``."""
        t = np.where(np.isfinite(self.target), self.target, np.nan)
        return self.grid.like({"elevation": self.elevation.copy(), "target_elevation": t, "loose_thickness": self.loose.copy()})

    def window(self, xmin: float, ymin: float, xmax: float, ymax: float) -> tuple[slice, slice]:
        """Row and column slices of the cells meeting a box (clipped; empty if outside)."""
        rows, cols = self.grid.shape
        r0, c0 = self.grid.rowcol(np.array([xmin]), np.array([ymax]))
        r1, c1 = self.grid.rowcol(np.array([xmax]), np.array([ymin]))
        rs = slice(int(np.clip(r0[0], 0, rows)), int(np.clip(r1[0] + 1, 0, rows)))
        cs = slice(int(np.clip(c0[0], 0, cols)), int(np.clip(c1[0] + 1, 0, cols)))
        return rs, cs

    def centers(self, rs: slice, cs: slice) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre (X, Y) of a window, float64 site coordinates."""
        rr = np.arange(rs.start, rs.stop)
        cc = np.arange(cs.start, cs.stop)
        x, _ = self.grid.xy(np.zeros_like(cc), cc)
        _, y = self.grid.xy(rr, np.zeros_like(rr))
        return np.meshgrid(x, y)

    def available_depth(self, rs: slice, cs: slice) -> np.ndarray:
        """Soil above the target per cell of a window (0 where unknown or not to be dug)."""
        h = self.elevation[rs, cs]
        with np.errstate(invalid="ignore"):
            a = h - self.target[rs, cs]
        return np.where(np.isfinite(a), np.maximum(a, 0.0), np.where(np.isfinite(h) & (self.target[rs, cs] == -np.inf), np.inf, 0.0))
