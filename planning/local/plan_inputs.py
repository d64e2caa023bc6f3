"""What the local planner needs from the global plan, derived from plan.json's base poses.

This one adapter computes, on the site grid, from the base poses in execution order:

* ``owner``: for every dig cell, the pose that digs it - the pose whose dig patch
  holds it (``BasePose.dig_patch`` / ``dig_patch_cells`` of the Plan, the rule of
  :mod:`planning.dig_order`: the *last* stand whose dig zones reach it; the cells of
  :func:`planning.dig_order.plan.dug_before` ``(plan, i)`` are ``0 <= owner < i``);
  -1 if no pose reaches it. The Plan's patches are cut from its area polygons, the
  local planner digs the cells of site.tif's mask: a mask cell outside every patch
  (a raster edge cell) stays -1 and is reported as unreached. The one adaptation the
  local planner makes is elsewhere (:func:`planning.local.mask.build_workspace`): a
  pose does not dig its patch cells under a future stand or corridor; they are left
  to the next pose that reaches them;
* ``footprint_last``: the last pose whose footprint (with the safety margin) covers
  the cell, and ``corridor_last``: the last pose ``j`` whose driving corridor to
  pose ``j + 1`` (convex hull of both footprints) covers it; -1 where none does.

A pose ``i`` must neither dump on nor dig the footprint or corridor of a pose still
to come (``footprint_last > i`` or ``corridor_last >= i``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import shapely

from planning.dig_order.plan import dig_patches, grid_cells
from planning.plan import Plan
from planning.workspace import footprint_polygon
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
    fps = [footprint_polygon(machine, x, y, t, margin=True) for x, y, t in poses]
    same_grid = tuple(plan.grid_shape) == tuple(grid.shape) and plan.grid_transform.almost_equals(grid.transform, precision=1e-9)
    stored = [p.dig_cells for p in plan.base_poses]
    if machine != plan.machine:  # another machine's zones: its own patches, by the same rule
        plan = dataclasses.replace(plan, machine=machine, base_poses=[dataclasses.replace(p, dig_patch=None, dig_cells=None) for p in plan.base_poses])
        stored = [None]
    patches = None if same_grid and all(c is not None for c in stored) else dig_patches(plan)
    for i in range(len(poses)):
        cells = stored[i] if patches is None else grid_cells(patches[i], grid.transform, grid.shape)
        if len(cells):
            owner[cells[:, 0], cells[:, 1]] = i  # patches are disjoint: one pose per cell
        _mark(grid, X, Y, fp_last, fps[i], i)
        if i + 1 < len(poses):
            _mark(grid, X, Y, corr_last, shapely.convex_hull(shapely.union(fps[i], fps[i + 1])), i)
    owner[~dig] = -1
    return PoseInputs(poses, [p.lane_id for p in plan.base_poses], owner, fp_last, corr_last)


def pose_distance(a: np.ndarray, b: np.ndarray) -> float:
    return math.hypot(float(a[0] - b[0]), float(a[1] - b[1]))
