"""Step 2: Boustrophedon cellular decomposition of a dig area for a coverage orientation θ.

No well-kept Python library decomposes a polygon with holes into Boustrophedon
cells (shapely clips, it does not sweep), so the sweep is written here on top of
shapely: rotate the area by −θ so the sweep direction is +x, cut it into slabs at
every vertex x (no vertex lies strictly inside a slab, so each slab piece is a
trapezoid with one vertical cross-section), then merge pieces of neighbouring slabs
that connect one-to-one. Pieces that do not merge are exactly the split and merge
events of the sweep line (the critical points of Choset's decomposition), so the
merged groups are the Boustrophedon cells. Degenerate inputs (vertical edges,
several vertices at one x) need no special case.

Corners: each cell's four extreme points in the sweep frame - min and max along the
sweep direction and across it - with ties broken going round the cell
(leftmost-lowest, lowest-rightmost, rightmost-highest, highest-leftmost), so an
axis-aligned rectangle gets its four geometric corners.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon

from planning.coverage.geometry import robust, union_all

CORNER_NAMES = ("left", "bottom", "right", "top")
_TOL = 1e-7


def to_sweep_frame(geom, theta: float):
    """Rotate world(-local) geometry by −θ about the origin: the sweep direction becomes +x."""
    return affinity.rotate(geom, -theta, origin=(0.0, 0.0), use_radians=True)


def from_sweep_frame(geom, theta: float):
    return affinity.rotate(geom, theta, origin=(0.0, 0.0), use_radians=True)


def _polygons(geom) -> list[Polygon]:
    return [g for g in shapely.get_parts(geom) if isinstance(g, Polygon) and not g.is_empty and g.area > 0]


def _vertex_xs(poly: Polygon) -> np.ndarray:
    xs = np.concatenate([np.asarray(poly.exterior.coords)[:, 0]] + [np.asarray(r.coords)[:, 0] for r in poly.interiors])
    xs = np.unique(xs)
    keep = np.concatenate([[True], np.diff(xs) > _TOL * max(1.0, float(np.abs(xs).max()))])
    return xs[keep]


def _intervals_at(pieces: list[Polygon], x: np.ndarray, y0: float, y1: float) -> np.ndarray:
    """(lo, hi) of each piece's vertical cross-section at x[i] (NaN if it misses)."""
    lines = shapely.linestrings(np.stack([np.column_stack([x, np.full_like(x, y0)]), np.column_stack([x, np.full_like(x, y1)])], axis=1))
    cuts = robust(shapely.intersection, np.asarray(pieces, dtype=object), lines)
    b = shapely.bounds(cuts)
    return b[:, [1, 3]]


def boustrophedon_cells_sweep(area_sweep: Polygon | MultiPolygon) -> list[Polygon]:
    """Cells of an area already in the sweep frame, ordered by the sweep (min x)."""
    cells: list[Polygon] = []
    for poly in _polygons(area_sweep):
        cells.extend(_decompose(poly))
    cells.sort(key=lambda c: (c.bounds[0], c.bounds[1]))
    return cells


def _decompose(poly: Polygon) -> list[Polygon]:
    xs = _vertex_xs(poly)
    _, ymin, _, ymax = poly.bounds
    y0, y1 = ymin - 1.0, ymax + 1.0
    slabs = shapely.box(xs[:-1], y0, xs[1:], y1)
    cut = robust(shapely.intersection, poly, slabs)
    pieces: list[Polygon] = []
    slab_of: list[int] = []
    for i, g in enumerate(cut):
        for p in _polygons(g):
            pieces.append(p)
            slab_of.append(i)
    if not pieces:
        return []
    slab_of_a = np.asarray(slab_of)
    width = xs[1:] - xs[:-1]
    # Cross-sections just inside each piece's left and right edges (pieces are trapezoids).
    d = np.minimum(1e-6, 0.25 * width[slab_of_a])
    left = _intervals_at(pieces, xs[slab_of_a] + d, y0, y1)
    right = _intervals_at(pieces, xs[slab_of_a + 1] - d, y0, y1)
    n = len(pieces)
    right_nb: list[list[int]] = [[] for _ in range(n)]
    left_nb: list[list[int]] = [[] for _ in range(n)]
    by_slab: dict[int, list[int]] = {}
    for idx, s in enumerate(slab_of):
        by_slab.setdefault(s, []).append(idx)
    tol = 1e-5
    for s, members in by_slab.items():
        for a in members:
            for b in by_slab.get(s + 1, []):
                overlap = min(right[a, 1], left[b, 1]) - max(right[a, 0], left[b, 0])
                if overlap > tol:
                    right_nb[a].append(b)
                    left_nb[b].append(a)
    # Union-find over one-to-one connections.
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a in range(n):
        if len(right_nb[a]) == 1:
            b = right_nb[a][0]
            if len(left_nb[b]) == 1:
                parent[find(b)] = find(a)
    groups: dict[int, list[Polygon]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(pieces[i])
    cells = []
    for members in groups.values():
        u = union_all(members)
        for p in _polygons(u):
            cells.append(_clean(p))
    return cells


def _clean(p: Polygon) -> Polygon:
    """Drop the slab cuts' collinear vertices, keeping the polygon valid."""
    q = shapely.simplify(p, 0.0)
    if isinstance(q, Polygon) and q.is_valid and not q.is_empty:
        return q
    if p.is_valid:
        return p
    fixed = [g for g in _polygons(shapely.make_valid(p))]
    return max(fixed, key=lambda g: g.area) if fixed else p


def boustrophedon_cells(area: Polygon | MultiPolygon, theta: float) -> list[Polygon]:
    """Boustrophedon cells of ``area`` for the sweep direction θ (rad, CCW from +x), in the area's frame."""
    return [from_sweep_frame(c, theta) for c in boustrophedon_cells_sweep(to_sweep_frame(area, theta))]


def merge_small_cells(cells: list[Polygon], min_area: float) -> list[Polygon]:
    """Merge cells under ``min_area`` into the neighbour they share the longest boundary with.

    Oblique sweeps over rectilinear outlines cut off sliver triangles that would each
    cost a lane of their own; merged, the neighbour's lanes cover them (lanes handle
    cells that are not x-monotone, see :mod:`planning.coverage.lanes`).
    """
    cells = list(cells)
    if min_area <= 0:
        return cells
    while len(cells) > 1:
        small = [i for i, c in enumerate(cells) if c.area < min_area]
        if not small:
            break
        i = min(small, key=lambda k: cells[k].area)
        grown = cells[i].buffer(1e-6, join_style="mitre")
        best, best_len = -1, 1e-5
        for j, c in enumerate(cells):
            if j != i:
                shared = robust(shapely.intersection, c.boundary, grown).length
                if shared > best_len:
                    best, best_len = j, shared
        if best < 0:
            break
        merged = union_all([cells[i], cells[best]])
        if not isinstance(merged, Polygon):
            merged = merged.buffer(1e-7, join_style="mitre").buffer(-1e-7, join_style="mitre")
            if not isinstance(merged, Polygon):
                break
        cells[best] = _clean(merged)
        del cells[i]
    cells.sort(key=lambda c: (c.bounds[0], c.bounds[1]))
    return cells


def cell_corners_sweep(cell_sweep: Polygon) -> list[tuple[float, float]]:
    """The four extreme points (left, bottom, right, top) of a cell in the sweep frame."""
    xy = np.asarray(cell_sweep.exterior.coords)[:-1]
    x, y = xy[:, 0], xy[:, 1]
    tol = 1e-6 * max(1.0, float(np.abs(xy).max()))

    def pick(primary: np.ndarray, lowest: bool, secondary: np.ndarray, sec_lowest: bool) -> tuple[float, float]:
        ext = primary.min() if lowest else primary.max()
        cand = np.flatnonzero(np.abs(primary - ext) <= tol)
        j = cand[np.argmin(secondary[cand])] if sec_lowest else cand[np.argmax(secondary[cand])]
        return float(x[j]), float(y[j])

    return [
        pick(x, True, y, True),  # left: leftmost, then lowest
        pick(y, True, x, False),  # bottom: lowest, then rightmost
        pick(x, False, y, False),  # right: rightmost, then highest
        pick(y, False, x, True),  # top: highest, then leftmost
    ]


def cell_corners(cell: Polygon, theta: float) -> list[tuple[float, float]]:
    """The four corners of a cell (in the area's frame) for the sweep direction θ."""
    c, s = np.cos(theta), np.sin(theta)
    out = []
    for px, py in cell_corners_sweep(to_sweep_frame(cell, theta)):
        out.append((float(c * px - s * py), float(s * px + c * py)))
    return out


__all__ = [
    "CORNER_NAMES",
    "boustrophedon_cells",
    "boustrophedon_cells_sweep",
    "cell_corners",
    "cell_corners_sweep",
    "from_sweep_frame",
    "merge_small_cells",
    "to_sweep_frame",
]
