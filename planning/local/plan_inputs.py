"""What the local planner needs from the global plan, derived from plan.json's base poses.

This one adapter computes, on the site grid, from the base poses in execution order
and the machine profile's zones (:mod:`planning.workspace`):

* ``owner``: for every dig cell, the pose that digs it - the *last* base pose whose
  dig zones reach it (its assigned dig patch); -1 if no pose reaches it;
* ``footprint_last``: the last pose whose footprint (with the safety margin) covers
  the cell, and ``corridor_last``: the last pose ``j`` whose driving corridor to
  pose ``j + 1`` (convex hull of both footprints) covers it; -1 where none does.

A pose ``i`` must neither dump on nor dig the footprint or corridor of a pose still
to come (``footprint_last > i`` or ``corridor_last >= i``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from planning.plan import Plan
from planning.workspace import footprint_polygon, points_in_dig_zones
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile


@dataclass
class PoseInputs:
    poses: np.ndarray  # (n, 3) x, y, yaw in the site CRS, execution order
    lanes: list[int]  # lane id per pose
    owner: np.ndarray  # int32 grid: pose index digging the cell, -1 none
    footprint_last: np.ndarray  # int32 grid
    corridor_last: np.ndarray  # int32 grid

    def future_blocked(self, i: int) -> np.ndarray:
        """Cells of the footprints and corridors of poses after ``i`` (and ``i``'s own stand)."""
        return (self.footprint_last >= i) | (self.corridor_last >= i)


def _window(grid: SiteGrid, bounds: tuple[float, float, float, float]) -> tuple[slice, slice]:
    rows, cols = grid.shape
    xmin, ymin, xmax, ymax = bounds
    (r0,), (c0,) = grid.rowcol(np.array([xmin]), np.array([ymax]))
    (r1,), (c1,) = grid.rowcol(np.array([xmax]), np.array([ymin]))
    return slice(int(np.clip(r0, 0, rows)), int(np.clip(r1 + 1, 0, rows))), slice(int(np.clip(c0, 0, cols)), int(np.clip(c1 + 1, 0, cols)))


def _mark(grid: SiteGrid, X: np.ndarray, Y: np.ndarray, out: np.ndarray, poly, value: int) -> None:
    rs, cs = _window(grid, poly.bounds)
    if rs.stop <= rs.start or cs.stop <= cs.start:
        return
    inside = shapely.contains_xy(poly, X[rs, cs], Y[rs, cs])
    out[rs, cs][inside] = value


def pose_inputs(plan: Plan, grid: SiteGrid, machine: MachineProfile, dig: np.ndarray) -> PoseInputs:
    """The adapter's arrays for ``plan`` on ``grid`` (``dig``: boolean dig cells)."""
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    X, Y = grid.cell_centers()
    owner = np.full(grid.shape, -1, dtype=np.int32)
    fp_last = np.full(grid.shape, -1, dtype=np.int32)
    corr_last = np.full(grid.shape, -1, dtype=np.int32)
    reach = max(z.r_max for z in machine.zones if z.dig)
    fps = [footprint_polygon(machine, x, y, t, margin=True) for x, y, t in poses]
    for i, (x, y, t) in enumerate(poses):
        rs, cs = _window(grid, (x - reach, y - reach, x + reach, y + reach))
        if rs.stop > rs.start and cs.stop > cs.start:
            hit = points_in_dig_zones(machine, x, y, t, X[rs, cs], Y[rs, cs]) & dig[rs, cs]
            owner[rs, cs][hit] = i  # later poses overwrite: the last stand to reach a cell digs it
        _mark(grid, X, Y, fp_last, fps[i], i)
        if i + 1 < len(poses):
            _mark(grid, X, Y, corr_last, shapely.convex_hull(shapely.union(fps[i], fps[i + 1])), i)
    return PoseInputs(poses, [p.lane_id for p in plan.base_poses], owner, fp_last, corr_last)


def pose_distance(a: np.ndarray, b: np.ndarray) -> float:
    return math.hypot(float(a[0] - b[0]), float(a[1] - b[1]))
