"""Footprint checks: a base pose must not touch obstacles, stand where it may not drive,
or stand on ground that is already dug.

Poses along a lane face ±u in the lane frame, so their footprints (with the safety
margin) are axis-aligned boxes there: one vectorised shapely predicate tests a whole
lane against a prepared geometry. Touching a dug cell's edge is allowed (the next
cell starts there); overlapping it is not - dug geometry is shrunk by ``DUG_TOL``.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.coverage.geometry import robust
from planning.coverage.lanes import to_lane_frame
from planning.geometry.footprint import FootprintBox
from sitemap.machine import MachineProfile

DUG_TOL = 1e-3  # m


def _lane_to_world(alpha: float, boxes: np.ndarray) -> np.ndarray:
    """Lane-frame (angle ``alpha``) geometries in the world frame."""
    c, s = math.cos(alpha), math.sin(alpha)
    rot = np.array([[c, s], [-s, c]])  # row vectors: world = lane @ rot
    return shapely.transform(np.asarray(boxes, dtype=object), lambda xy: xy @ rot)


class Blocker:
    """A region poses must not overlap.

    Kept in the world frame as its polygon parts in an STRtree with every part
    prepared, built once: a surveyed site's obstacles are thousands of specks, and
    rotating (or buffering) that geometry for every lane-frame angle is what made
    ``plan_site`` hang. Lane-frame footprint boxes are rotated to the world instead
    (four corners each), so one tree serves every θ.
    """

    def __init__(self, geom: BaseGeometry | None, shrink: float = 0.0) -> None:
        if geom is not None and not geom.is_empty and shrink > 0:
            geom = robust_buffer(geom, -shrink)
        self.geom = None if geom is None or geom.is_empty else geom
        parts = _polygonal_parts(self.geom) if self.geom is not None else np.empty(0, dtype=object)
        self.parts = parts
        if len(parts):
            shapely.prepare(parts)
        self.tree = shapely.STRtree(parts) if len(parts) else None

    def __bool__(self) -> bool:
        return self.geom is not None

    def in_frame(self, alpha: float) -> BaseGeometry | None:
        """The region in the lane frame of angle ``alpha`` (for drawing and tests)."""
        return None if self.geom is None else to_lane_frame(self.geom, alpha)

    def hits(self, geoms: np.ndarray) -> np.ndarray:
        """World-frame geometries that intersect the region (vectorised)."""
        geoms = np.asarray(geoms, dtype=object)
        out = np.zeros(len(geoms), dtype=bool)
        if self.tree is None or len(geoms) == 0:
            return out
        gi, pi = self.tree.query(geoms)  # envelope candidates, then the exact prepared test
        if len(gi):
            ok = shapely.intersects(self.parts[pi], geoms[gi])
            out[gi[ok]] = True
        return out

    def hits_boxes(self, alpha: float, boxes: np.ndarray) -> np.ndarray:
        """Lane-frame (angle ``alpha``) boxes that intersect the region."""
        if self.tree is None or len(boxes) == 0:
            return np.zeros(len(boxes), dtype=bool)
        return self.hits(_lane_to_world(alpha, boxes))

    def hits_segments(self, segments: np.ndarray) -> np.ndarray:
        """World-frame segments (or any geometries) that cross the region."""
        return self.hits(segments)


class DugCells:
    """The cells of one visiting order, dug one after another: every prefix's blocker at once.

    The corner DP and the lane tests need, after each visited cell, the region of the
    cells dug so far (shrunk by ``DUG_TOL``). Unioning and buffering that growing
    region anew after every cell costs time and memory quadratic in the cells (a city
    window has thousands), so every cell is shrunk once and its parts go into one
    STRtree; :meth:`dig` ranks a cell as dug next and returns a view that sees only
    the cells dug so far. The same ground, except the 2·``DUG_TOL`` seams between two
    dug neighbours (a footprint, metres wide, cannot meet only a seam).
    """

    def __init__(self, cells: list[BaseGeometry], shrink: float = DUG_TOL) -> None:
        parts, owner = [], []
        for c, cell in enumerate(cells):
            g = robust_buffer(cell, -shrink) if shrink > 0 else cell
            if not g.is_empty:
                ps = _polygonal_parts(g)
                parts.extend(ps.tolist())
                owner.extend([c] * len(ps))
        self.parts = np.asarray(parts, dtype=object)
        self.owner = np.asarray(owner, dtype=np.int64)
        if len(self.parts):
            shapely.prepare(self.parts)
        self.tree = shapely.STRtree(self.parts) if len(self.parts) else None
        self.rank = np.full(len(cells), np.iinfo(np.int64).max, dtype=np.int64)  # per cell: its place in the digging order
        self.n = 0
        self._nonempty = np.zeros(len(cells), dtype=bool)
        self._nonempty[self.owner] = True
        self._any = False  # some cell dug so far has ground left after the shrink

    def dig(self, c: int) -> _DugView:
        """Cell ``c`` dug next; the blocker of every cell dug so far."""
        self.rank[c] = self.n
        self.n += 1
        self._any = self._any or bool(self._nonempty[c])
        return _DugView(self, self.n, self._any)


class _DugView:
    """The first ``k`` cells dug of a :class:`DugCells`, as a blocker (the interface of :class:`Blocker`)."""

    def __init__(self, cells: DugCells, k: int, nonempty: bool) -> None:
        self._cells, self._k, self._any = cells, k, nonempty

    def __bool__(self) -> bool:
        return self._any

    def hits(self, geoms: np.ndarray) -> np.ndarray:
        geoms = np.asarray(geoms, dtype=object)
        out = np.zeros(len(geoms), dtype=bool)
        if not self._any or len(geoms) == 0:
            return out
        dc = self._cells
        gi, pi = dc.tree.query(geoms)
        keep = dc.rank[dc.owner[pi]] < self._k
        gi, pi = gi[keep], pi[keep]
        if len(gi):
            ok = shapely.intersects(dc.parts[pi], geoms[gi])
            out[gi[ok]] = True
        return out

    def hits_boxes(self, alpha: float, boxes: np.ndarray) -> np.ndarray:
        if not self._any or len(boxes) == 0:
            return np.zeros(len(boxes), dtype=bool)
        return self.hits(_lane_to_world(alpha, boxes))

    def hits_segments(self, segments: np.ndarray) -> np.ndarray:
        return self.hits(segments)


def _polygonal_parts(geom: BaseGeometry) -> np.ndarray:
    parts = shapely.get_parts(geom)
    while any(p.geom_type in ("GeometryCollection", "MultiPolygon", "MultiLineString", "MultiPoint") for p in parts):
        parts = shapely.get_parts(parts)
    return np.asarray([p for p in parts if not p.is_empty], dtype=object)


def robust_buffer(geom: BaseGeometry, distance: float) -> BaseGeometry:
    """``geom.buffer(distance)`` that survives GEOS topology errors (see :mod:`planning.coverage.geometry`)."""
    return robust(shapely.buffer, geom, distance)


class Footprints:
    """Footprint boxes of poses facing ±u in a lane frame."""

    def __init__(self, machine: MachineProfile, margin: bool = True) -> None:
        box = FootprintBox.of(machine, margin)
        self.hl, self.hw = box.half_length, box.half_width

    def boxes(self, u: np.ndarray, v: float | np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        v = np.broadcast_to(np.asarray(v, dtype=np.float64), u.shape)
        return shapely.box(u - self.hl, v - self.hw, u + self.hl, v + self.hw)


def footprint_overlaps(machine: MachineProfile, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, region: BaseGeometry, margin: bool = True) -> np.ndarray:
    """World-frame check for arbitrary headings (used by tests and validation)."""
    from planning.workspace import footprint_polygon

    polys = np.array([footprint_polygon(machine, float(a), float(b), float(c), margin) for a, b, c in zip(x, y, yaw)], dtype=object)
    if region is None or region.is_empty or len(polys) == 0:
        return np.zeros(len(polys), dtype=bool)
    return shapely.intersects(region, polys)


__all__ = ["Blocker", "DUG_TOL", "DugCells", "robust_buffer", "Footprints", "footprint_overlaps"]
