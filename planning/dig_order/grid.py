"""The grid evaluation of the dig-order predicate (:mod:`planning.dig_order`), for the search.

The ground is sampled on a grid of points of one dig area (plus points along its
boundary, just inside); a stand's reach and its footprint become index sets of
that grid (KD-tree queries, cached per pose), and the "last stand to reach" of
every point is one integer array, so a candidate pattern appended to a fixed
prefix is tested without copying it. Fast enough for the thousands of candidate
patterns the repair tries; blind to slivers thinner than the grid, which the exact
evaluation (:mod:`planning.dig_order.exact`) sees.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.geometry.footprint import FootprintBox
from planning.geometry.zones import in_zones
from sitemap.machine import MachineProfile

AFTER = 1 << 40  # pose numbers of appended candidates: after any earlier pose
PRIOR = -2  # in a reach array: reached by a stand of an area planned before (before every stand of this one)
UNREACHED = -1


def boundary_points(area: BaseGeometry, inset: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` m along the area's boundary moved ``inset`` m inside it."""
    inner = area.buffer(-inset, join_style="mitre")
    if inner.is_empty:
        return np.zeros(0), np.zeros(0)
    pts = []
    for ring in shapely.get_parts(shapely.get_rings(shapely.get_parts(inner))):
        n = max(1, int(math.ceil(ring.length / spacing)))
        pts.append(shapely.get_coordinates(shapely.line_interpolate_point(ring, np.arange(n) * (ring.length / n))))
    xy = np.concatenate(pts) if pts else np.zeros((0, 2))
    return xy[:, 0], xy[:, 1]


def grid_points(area: BaseGeometry, sample: float, rows: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """The centres of a ``sample``-m grid over the area's box that lie in the area, row
    by row (x fastest). Built ``rows`` grid rows at a time: the box of a city window's
    street network holds tens of millions of points, most of them outside."""
    x0, y0, x1, y1 = area.bounds
    xs, ys = np.arange(x0 + sample / 2, x1, sample), np.arange(y0 + sample / 2, y1, sample)
    shapely.prepare(area)
    px, py = [], []
    for r in range(0, len(ys), rows):
        gx, gy = np.meshgrid(xs, ys[r : r + rows])
        inside = shapely.contains_xy(area, gx, gy)
        px.append(gx[inside])
        py.append(gy[inside])
    if not px:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(px), np.concatenate(py)


class DigOrderCheck:
    """Exact test that no stand is on dug ground, whoever digs what.

    Which stand digs a patch of ground is the local planner's choice; the only safe
    reading of a pose sequence is: a patch is dug by the *last* stand whose dig zones
    reach it. A stand is then on dug ground iff its footprint covers a patch of the
    area that some earlier stand reaches and no later one does. Tested on a grid of
    points of the area, the footprint without safety margin shrunk by ``shrink``.

    ``margin`` > 0 makes the test hold on any finer sampling of the ground (a
    benchmark's raster): a point counts as reached by a stand if the disk of that
    radius round it touches the stand's dig zones (each zone's range and bearing
    limits widened), and as reached *again* by a later stand only if the disk of
    ``sure_margin`` lies in them (sampled at the centre and 8 points in polar steps;
    default 0: the exact zones). With ``margin`` ≥ the grid's half diagonal, a sliver
    of ground an earlier stand reaches by a few centimetres and a later one misses
    by as little - invisible on the grid - is seen at the grid point beside it.
    One reach array still carries both: a point's entry is the last stand that
    surely reaches it, or else the first that maybe does (:meth:`mark`).
    """

    def __init__(
        self, machine: MachineProfile, area: BaseGeometry, sample: float = 0.25, shrink: float = 0.1, margin: float = 0.0, sure_margin: float | None = None
    ) -> None:
        from scipy.spatial import cKDTree

        self.machine = machine
        self.px, self.py = grid_points(area, sample)
        self.n_grid = len(self.px)  # the grid points (each stands for sample² m²); boundary points follow
        # The grid misses the slivers between its points and the area's boundary, where
        # a finer grid (the benchmark's) finds ground dug before a stand: points along
        # the boundary, just inside, close that gap.
        bx, by = boundary_points(area, inset=min(0.05, sample / 4), spacing=sample / 2)
        self.px, self.py = np.concatenate([self.px, bx]), np.concatenate([self.py, by])
        self.tree = cKDTree(np.column_stack([self.px, self.py])) if len(self.px) else None
        self.box = FootprintBox.of(machine, margin=False, grow=-shrink, floor=0.0)  # the ground a stand stands on
        self.margin = float(margin)
        self.sure_margin = float(margin) if sure_margin is None else float(sure_margin)
        self.zones = [z for z in machine.zones if z.dig]
        self.reach_m = max((z.r_max for z in self.zones), default=machine.r_max) + self.margin
        self._reach_cache: dict[tuple[float, float, float], np.ndarray] = {}
        self._under_cache: dict[tuple[float, float, float], np.ndarray] = {}
        self._scratch = np.zeros(len(self.px), dtype=np.int64)
        self._mark = np.zeros(len(self.px), dtype=bool)
        self.base: np.ndarray | None = None  # reach of the stands before this sequence (:meth:`set_prior`)

    def forget(self) -> None:
        """Drop the per-stand caches: the repair of a new orientation tests other stands
        (kept, they grew with every θ tried - the most memory a large window held)."""
        self._reach_cache.clear()
        self._under_cache.clear()

    def set_prior(self, poses: np.ndarray | None) -> None:
        """Stands planned before this sequence (another area's, world order before it):
        the ground they reach counts as reached before every stand of the sequence
        (``PRIOR``), so a stand may stand on it only if a later stand reaches it again."""
        self.base = None
        if poses is None or self.tree is None or not len(poses):
            return
        base = np.full(len(self.px), UNREACHED, dtype=np.int64)
        for x, y, yaw in np.asarray(poses, dtype=np.float64).reshape(-1, 3):
            sure, maybe = self._reach(x, y, yaw)
            base[sure] = PRIOR
            base[maybe] = PRIOR
        self.base = base if (base == PRIOR).any() else None

    def violations(self, poses: np.ndarray) -> np.ndarray:
        """Boolean per pose (N × 3: x, y, yaw in order): stands on ground dug before it."""
        return self.conflicts(poses)[0]

    def conflicts(self, poses: np.ndarray) -> tuple[np.ndarray, dict[int, set[int]]]:
        """(violations, {pose: the earlier poses that last reach the ground under it})."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if self.tree is None or len(poses) == 0:
            return np.zeros(len(poses), dtype=bool), {}
        return self.stands_on_dug(poses, self.reach(poses))

    @staticmethod
    def _key(x: float, y: float, yaw: float) -> tuple[float, float, float]:
        # Exact floats: a pattern's stands are computed the same way every time.
        return (float(x), float(y), float(yaw))

    def reached(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Indices of the grid points the pose's dig zones surely reach (cached: the
        repair tests the same stands in many combinations)."""
        return self._reach(x, y, yaw)[0]

    def _reach(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """(points surely reached, points maybe reached) by the pose; the second is
        empty without ``margin``."""
        key = self._key(x, y, yaw)
        hit = self._reach_cache.get(key)
        if hit is None:
            idx = np.asarray(self.tree.query_ball_point((x, y), self.reach_m), dtype=np.intp)  # intp: numpy indexes with it without a copy
            if len(idx):
                sure, maybe = self._in_zones(x, y, yaw, self.px[idx], self.py[idx])
                hit = (idx[sure], idx[maybe])
            else:
                hit = (idx, idx)
            self._reach_cache[key] = hit
        return hit

    def _in_zones(self, x: float, y: float, yaw: float, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = px - x, py - y
        r = np.hypot(dx, dy)
        a = np.arctan2(dy, dx) - yaw
        if self.margin <= 0:
            inside = self._polar_in(r, a)
            return inside, np.zeros_like(inside)
        every = self._polar_in(r, a)
        some = self._polar_in(r, a, self.margin) if self.margin > 0 else every
        d = self.sure_margin
        if d > 0:  # the disk round the point inside the zones: centre and 8 samples on it
            da = np.arcsin(np.minimum(1.0, d / np.maximum(r, d)))  # the disk's angular half-width at r
            for dr in (-d, 0.0, d):
                for s in (-1.0, 0.0, 1.0):
                    if dr or s:
                        every &= self._polar_in(r + dr, a + s * da)
        return every, some & ~every

    def _polar_in(self, r: np.ndarray, a: np.ndarray, grow: float = 0.0) -> np.ndarray:
        """In any dig zone, for points at range ``r`` and bearing ``a`` from the heading;
        ``grow``: each zone widened to cover every point within that distance."""
        return in_zones(self.zones, r, a, grow)

    def mark(self, last: np.ndarray, x: float, y: float, yaw: float, index: int) -> None:
        """Enter stand ``index`` (after every stand already in ``last``) into ``last``: it
        becomes the last stand of the points it surely reaches, and the first of the
        points it maybe reaches that nobody reached before."""
        sure, maybe = self._reach(x, y, yaw)
        if len(maybe):
            last[maybe[last[maybe] == UNREACHED]] = index
        last[sure] = index

    def under(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Indices of the grid points under the pose's (shrunk) footprint (cached)."""
        key = self._key(x, y, yaw)
        hit = self._under_cache.get(key)
        if hit is None:
            idx = np.asarray(self.tree.query_ball_point((x, y), self.box.half_diagonal), dtype=np.intp)
            if len(idx):
                idx = idx[self.box.contains(x, y, yaw, self.px[idx], self.py[idx])]
            hit = idx
            self._under_cache[key] = hit
        return hit

    def reach(self, poses: np.ndarray, last: np.ndarray | None = None, offset: int = 0) -> np.ndarray:
        """Per grid point, the index of the last pose whose dig zones reach it (−1: none;
        ``PRIOR``: only stands before the sequence, :meth:`set_prior`).

        ``last``/``offset``: continue an earlier sequence (``poses`` are numbered from
        ``offset``), so a fixed prefix is swept once and candidates are appended to it.
        """
        if last is None:
            last = self.base.copy() if self.base is not None else np.full(len(self.px), UNREACHED, dtype=np.int64)
        else:
            last = last.copy()
        if self.tree is None:
            return last
        for i, (x, y, yaw) in enumerate(np.asarray(poses, dtype=np.float64).reshape(-1, 3)):
            self.mark(last, x, y, yaw, offset + i)
        return last

    def stands_on_dug(self, poses: np.ndarray, last: np.ndarray, offset: int = 0) -> tuple[np.ndarray, dict[int, set[int]]]:
        """Which of ``poses`` (numbered from ``offset``) stand on ground whose last reach is an earlier pose."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        bad = np.zeros(len(poses), dtype=bool)
        who: dict[int, set[int]] = {}
        if self.tree is None:
            return bad, who
        for k, (x, y, yaw) in enumerate(poses):
            i = offset + k
            idx = self.under(x, y, yaw)
            if not len(idx):
                continue
            li = last[idx]
            done = (li != UNREACHED) & (li < i)
            if done.any():
                bad[k] = True
                who[i] = set(li[done].tolist())
        return bad, who

    def appended_violations(self, last: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Which of ``poses``, appended to the sequence whose reach is ``last``, stand on
        ground only poses before them reach - without copying ``last`` (cheap per candidate)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n = len(poses)
        bad = np.zeros(n, dtype=bool)
        if self.tree is None or n == 0:
            return bad
        reach = [self._reach(*p) for p in poses]
        # Scratch arrays over the whole grid, reset after use: no copy of ``last``.
        sc, mark = self._scratch, self._mark
        for i, (r, maybe) in enumerate(reach):
            if len(maybe):  # first reach of points nobody reached (as in :meth:`mark`)
                m = maybe[~mark[maybe] & (last[maybe] == UNREACHED)]
                sc[m] = AFTER + i
                mark[m] = True
            sc[r] = AFTER + i  # appended poses come after every earlier one
            mark[r] = True
        for i, p in enumerate(poses):
            u = self.under(*p)
            if len(u):
                li = np.where(mark[u], sc[u], last[u])
                bad[i] = bool(((li != UNREACHED) & (li < AFTER + i)).any())
        for r, maybe in reach:
            mark[r] = False
            mark[maybe] = False
        return bad


__all__ = ["AFTER", "PRIOR", "UNREACHED", "DigOrderCheck", "boundary_points", "grid_points"]
