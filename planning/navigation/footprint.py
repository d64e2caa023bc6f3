"""Fast, conservative footprint test on a grid: the validity checker of the navigation planner.

A state ``(x, y, yaw)`` is valid when its oriented footprint rectangle overlaps no
cell of a layer. OMPL calls this tens of thousands of times a leg from Python, so
each call first tries two distance-transform bounds (one lookup each) and only in
the band between them tests the layer's cells near the rectangle exactly:

* accept: the nearest layer cell centre is farther than the rectangle's
  circumradius plus two cell half-diagonals - no layer cell can reach it;
* reject: a layer cell centre lies strictly inside the rectangle's inscribed circle;
* otherwise: separating-axis test of the rectangle against every layer cell square
  in its bounding box (exact for a rectangle and a square; touching is no overlap) or,
  when the map keeps the polygons its ``blocked`` raster was made from
  (``NavigationMap.blocked_exact``), shapely's test against those polygons: a stand
  flush against a building is then valid although the cells the wall touches are not.

Written here because no library offers an oriented-box-vs-raster test; shapely
would be exact too but an order of magnitude slower per call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.navigation.occupancy import NavigationMap

_EPS = 1e-9


@dataclass
class _Layer:
    mask: np.ndarray
    edt: np.ndarray
    a: float  # half length
    b: float  # half width (a >= b)
    exact: BaseGeometry | None = None  # the polygons the mask was rasterised from (prepared)

    def __post_init__(self) -> None:
        # k discs of radius cover_r centred along the axis cover the rectangle; discs of
        # radius b at `inner` lie inside it.
        k = max(1, 2 * int(math.ceil(self.a / self.b)))  # more discs: a thinner band left to the exact test
        half = self.a / k
        self.cover = [-self.a + half * (2 * i + 1) for i in range(k)]
        self.cover_r = math.hypot(half, self.b)
        self.circum = math.hypot(self.a, self.b)
        n = max(2, k + 1)
        self.inner = [-(self.a - self.b) + 2 * (self.a - self.b) * i / (n - 1) for i in range(n)]


def _rectangle_hits(geom: BaseGeometry, x: float, y: float, cs: float, sn: float, a: float, b: float) -> bool:
    """Whether the rectangle (centre x, y; axis cos/sin; half sides a, b) overlaps ``geom``
    (shrunk by 1 µm: touching is not overlapping, as in the re-check)."""
    a, b = a - 1e-6, b - 1e-6
    ua, ub, va, vb = a * cs, a * sn, -b * sn, b * cs  # the half axes u·a and v·b in x, y
    ring = [(x + ua + va, y + ub + vb), (x - ua + va, y - ub + vb), (x - ua - va, y - ub - vb), (x + ua - va, y + ub - vb)]
    return bool(geom.intersects(shapely.Polygon(ring)))


class FootprintChecker:
    """``checker(x, y, yaw)`` -> None if valid, else the name of the layer hit."""

    def __init__(self, nav: NavigationMap, half_extents_margin: tuple[float, float], half_extents_plain: tuple[float, float]) -> None:
        self.nav = nav
        t = nav.transform
        self.x0, self.y1, self.res = float(t.c), float(t.f), float(t.a)
        self.rows, self.cols = nav.shape
        self.g = self.res / 2.0  # cell half side
        self.h = self.res / math.sqrt(2.0)  # cell half diagonal
        exact = None
        if nav.blocked_exact is not None:
            x0, y0, x1, y1 = nav.bounds
            exact = shapely.clip_by_rect(nav.blocked_exact, x0 - 1.0, y0 - 1.0, x1 + 1.0, y1 + 1.0)
            shapely.prepare(exact)
        self.layers: dict[str, _Layer] = {"blocked": _Layer(nav.blocked, nav.edt("blocked"), *half_extents_margin, exact=exact)}
        if nav.dug.any():
            self.layers["dug"] = _Layer(nav.dug, nav.edt("dug"), *half_extents_plain)
        self.calls = 0
        self.x1 = self.x0 + self.cols * self.res
        self.y0 = self.y1 - self.rows * self.res
        self.a_max = max(L.a for L in self.layers.values())
        self.b_max = max(L.b for L in self.layers.values())

    def __call__(self, x: float, y: float, yaw: float) -> str | None:
        self.calls += 1
        r = int(math.floor((self.y1 - y) / self.res))
        c = int(math.floor((x - self.x0) / self.res))
        if not (0 <= r < self.rows and 0 <= c < self.cols):
            return "off_map"
        # The rectangle's bounding box is attained by its corners: outside the grid = off the map.
        cs, sn = abs(math.cos(yaw)), abs(math.sin(yaw))
        ex = self.a_max * cs + self.b_max * sn
        ey = self.a_max * sn + self.b_max * cs
        if x - ex < self.x0 or x + ex > self.x1 or y - ey < self.y0 or y + ey > self.y1:
            return "off_map"
        for name, L in self.layers.items():
            if not self._free(L, x, y, yaw, r, c):
                return name
        return None

    def _edt_at(self, L: _Layer, x: float, y: float) -> float:
        r = int((self.y1 - y) / self.res)
        c = int((x - self.x0) / self.res)
        if 0 <= r < self.rows and 0 <= c < self.cols and x >= self.x0 and y <= self.y1:
            return float(L.edt[r, c])
        return 0.0

    def _free(self, L: _Layer, x: float, y: float, yaw: float, r: int, c: int) -> bool:
        if float(L.edt[r, c]) > L.circum + 2.0 * self.h:  # the circumscribed disc is clear: one lookup
            return True
        cs, sn = math.cos(yaw), math.sin(yaw)
        # Accept: the discs covering the rectangle are all clear.
        ok = True
        for t in L.cover:
            if self._edt_at(L, x + t * cs, y + t * sn) <= L.cover_r + 2.0 * self.h:
                ok = False
                break
        if ok:
            return True
        # Reject: a layer cell centre inside a disc inscribed in the rectangle.
        for t in L.inner:
            if self._edt_at(L, x + t * cs, y + t * sn) + self.h < L.b - _EPS:
                return False
        if L.exact is not None:
            return not _rectangle_hits(L.exact, x, y, cs, sn, L.a, L.b)
        ex = L.a * abs(cs) + L.b * abs(sn)  # half extents of the rectangle's bounding box
        ey = L.a * abs(sn) + L.b * abs(cs)
        c0 = max(int(math.floor((x - ex - self.x0) / self.res)), 0)
        c1 = min(int(math.floor((x + ex - self.x0) / self.res)) + 1, self.cols)
        r0 = max(int(math.floor((self.y1 - (y + ey)) / self.res)), 0)
        r1 = min(int(math.floor((self.y1 - (y - ey)) / self.res)) + 1, self.rows)
        if c0 >= c1 or r0 >= r1:
            return True
        rr, cc = np.nonzero(L.mask[r0:r1, c0:c1])
        if rr.size == 0:
            return True
        dx = self.x0 + (cc + c0 + 0.5) * self.res - x
        dy = self.y1 - (rr + r0 + 0.5) * self.res - y
        # Separating axes: the grid's x and y, and the rectangle's u and v.
        gx = self.g * (abs(cs) + abs(sn))  # the square's half projection on u or v
        hit = (np.abs(dx) < self.g + ex - _EPS) & (np.abs(dy) < self.g + ey - _EPS)
        hit &= np.abs(dx * cs + dy * sn) < L.a + gx - _EPS
        hit &= np.abs(-dx * sn + dy * cs) < L.b + gx - _EPS
        return not bool(hit.any())
