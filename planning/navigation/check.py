"""The independent re-check of a path: shapely footprints every 0.05 m against the layers.

It shares nothing with the planner's raster checker (:mod:`planning.navigation.footprint`)
but the layers themselves: the path's states are re-sampled by linear interpolation
(x, y and the shorter way round in yaw; between states ≤ 0.25 m apart on arcs of the
turning radius this departs from the curve by millimetres), each footprint is a
shapely rectangle, and it is tested against

* the blocked cells as squares (or the obstacle polygons a map was rasterised from)
  and the map's extent, with the safety margin;
* the dug region eroded by the map's ``dug_tolerance_m``, without the margin.

Touching is not overlapping: rectangles are shrunk by 1 µm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.navigation.occupancy import NavigationMap
from planning.workspace import footprint_half_extents
from sitemap.machine import MachineProfile

_SHRINK = 1e-6


@dataclass
class Recheck:
    states: int = 0
    collision: int = 0
    dug: int = 0
    off_map: int = 0

    @property
    def invalid(self) -> int:
        return self.collision + self.dug + self.off_map

    def __iadd__(self, other: Recheck) -> Recheck:
        self.states += other.states
        self.collision += other.collision
        self.dug += other.dug
        self.off_map += other.off_map
        return self


def resample(states: np.ndarray, step: float = 0.05) -> np.ndarray:
    """States every ≤ ``step`` m (in x, y) by linear interpolation between the given ones."""
    s = np.asarray(states, dtype=np.float64).reshape(-1, 3)
    if len(s) < 2:
        return s
    out = [s[:1]]
    for a, b in zip(s[:-1], s[1:]):
        n = max(1, int(math.ceil(math.hypot(b[0] - a[0], b[1] - a[1]) / step)))
        t = (np.arange(1, n + 1) / n)[:, None]
        dyaw = math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))
        out.append(np.column_stack([a[0] + t[:, 0] * (b[0] - a[0]), a[1] + t[:, 0] * (b[1] - a[1]), a[2] + t[:, 0] * dyaw]))
    return np.vstack(out)


def rectangles(states: np.ndarray, hl: float, hw: float) -> np.ndarray:
    """Shapely footprint rectangles (half length ``hl``, half width ``hw``) of states (N × 3)."""
    u = np.array([hl, -hl, -hl, hl, hl])
    v = np.array([hw, hw, -hw, -hw, hw])
    c, s = np.cos(states[:, 2])[:, None], np.sin(states[:, 2])[:, None]
    x = states[:, 0:1] + c * u - s * v
    y = states[:, 1:2] + s * u + c * v
    return shapely.polygons(np.stack([x, y], axis=-1))


def _blocked_parts(nav: NavigationMap, around: tuple[float, float, float, float]) -> np.ndarray:
    if nav.blocked_geom is not None:
        return np.asarray(shapely.get_parts(nav.blocked_geom), dtype=object)
    # The blocked cells near the path, as squares.
    t = nav.transform
    x0, y0, x1, y1 = around
    c0, c1 = max(int((x0 - t.c) / t.a), 0), min(int(math.ceil((x1 - t.c) / t.a)), nav.shape[1])
    r0, r1 = max(int((y1 - t.f) / t.e), 0), min(int(math.ceil((y0 - t.f) / t.e)), nav.shape[0])
    if c0 >= c1 or r0 >= r1:
        return np.empty(0, dtype=object)
    rr, cc = np.nonzero(nav.blocked[r0:r1, c0:c1])
    xs = t.c + (cc + c0) * t.a
    ys = t.f + (rr + r0) * t.e
    return shapely.box(xs, ys + t.e, xs + t.a, ys)


def recheck_states(
    states: np.ndarray,
    nav: NavigationMap,
    dug: BaseGeometry | None,
    machine: MachineProfile,
    dug_tolerance_m: float,
    step: float = 0.05,
    dug_core: BaseGeometry | None = None,
) -> Recheck:
    """Counts of re-sampled states in collision, on dug ground or off the map.

    ``dug_core``: ``dug`` already eroded by ``dug_tolerance_m`` (saves the buffer)."""
    dense = resample(states, step)
    out = Recheck(states=len(dense))
    if len(dense) == 0:
        return out
    hl, hw = footprint_half_extents(machine, margin=True)
    feet = rectangles(dense, hl - _SHRINK, hw - _SHRINK)
    pad = math.hypot(hl, hw) + 1.0
    around = (dense[:, 0].min() - pad, dense[:, 1].min() - pad, dense[:, 0].max() + pad, dense[:, 1].max() + pad)
    off = ~shapely.within(feet, nav.extent)
    parts = _blocked_parts(nav, around)
    hit = np.zeros(len(dense), dtype=bool)
    if len(parts):
        tree = shapely.STRtree(parts)
        idx = tree.query(feet, predicate="intersects")
        hit[np.unique(idx[0])] = True
    on_dug = np.zeros(len(dense), dtype=bool)
    if dug is not None and not dug.is_empty:
        core = dug_core if dug_core is not None else dug.buffer(-dug_tolerance_m)
        if not core.is_empty:
            shapely.prepare(core)
            hl0, hw0 = footprint_half_extents(machine, margin=False)
            on_dug = shapely.intersects(rectangles(dense, hl0 - _SHRINK, hw0 - _SHRINK), core)
    out.off_map = int(off.sum())
    out.collision = int((hit & ~off).sum())
    out.dug = int((on_dug & ~off & ~hit).sum())
    return out
