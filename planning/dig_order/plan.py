"""Dig patches and dug-before regions of a :class:`planning.plan.Plan`, from the Plan alone.

The entry points of the stages that follow the global planner:

* :func:`patch_of` - the dig ground base pose ``i`` is the last stand to reach
  (what the local planner digs from it);
* :func:`dug_before` - the ground dug before the machine stands at pose ``i``
  (the union of the earlier poses' patches: what the navigation planner must not
  drive or stand on);
* :func:`dig_patches` - all patches: the plan's own (``BasePose.dig_patch``), or,
  for a plan without them (schema 1.0.0 files, other planners), computed from its
  areas, machine and poses by the exact evaluation
  (:meth:`planning.dig_order.exact.DugGroundAudit.patches`);
* :func:`grid_cells` - the site grid cells (row, col) whose centres lie in a patch;
  :func:`cell_runs` / :func:`cells_of_runs` - those cells as row runs (plan.json).

Coordinates are the plan's CRS.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import shapely
from affine import Affine
from shapely.geometry.base import BaseGeometry

from planning.dig_order.exact import DugGroundAudit

if TYPE_CHECKING:
    from planning.plan import Plan

__all__ = ["cell_runs", "cells_of_runs", "compute_patches", "dig_patches", "dug_before", "grid_cells", "patch_of"]


def compute_patches(plan: Plan, tolerance: float = 1e-3) -> list[BaseGeometry]:
    """Every pose's dig patch from the plan's areas (the dig ground), machine and poses."""
    dig = shapely.union_all([a.polygon for a in plan.areas]) if plan.areas else shapely.Polygon()
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    return DugGroundAudit(plan.machine, dig, tolerance=tolerance).patches(poses)


def dig_patches(plan: Plan) -> list[BaseGeometry]:
    """The dig patch of every base pose, in execution order."""
    stored = [p.dig_patch for p in plan.base_poses]
    if all(g is not None for g in stored):
        return stored  # type: ignore[return-value]
    return compute_patches(plan)


def patch_of(plan: Plan, i: int) -> BaseGeometry:
    """The dig ground base pose ``i`` is the last stand to reach."""
    g = plan.base_poses[i].dig_patch
    return g if g is not None else dig_patches(plan)[i]


def dug_before(plan: Plan, i: int) -> BaseGeometry:
    """The ground dug before the machine stands at base pose ``i``: the union of the
    patches of poses ``0 .. i-1`` (empty for the first pose)."""
    if not 0 <= i < len(plan.base_poses):
        raise IndexError(f"pose {i} is not in the plan ({len(plan.base_poses)} poses)")
    earlier = [g for g in dig_patches(plan)[:i] if not g.is_empty]
    return shapely.union_all(earlier) if earlier else shapely.Polygon()


def grid_cells(patch: BaseGeometry, transform: Affine, shape: tuple[int, int]) -> np.ndarray:
    """The cells (row, col; K × 2, row-major order) of the grid ``transform``/``shape``
    whose centres lie in ``patch`` (closed: centres on its edge count)."""
    rows, cols = int(shape[0]), int(shape[1])
    if patch is None or patch.is_empty or rows <= 0 or cols <= 0:
        return np.zeros((0, 2), dtype=np.int64)
    inv = ~transform
    x0, y0, x1, y1 = patch.bounds
    cc, rr = inv @ (np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1]))
    r0, r1 = max(0, int(np.floor(rr.min()))), min(rows, int(np.ceil(rr.max())) + 1)
    c0, c1 = max(0, int(np.floor(cc.min()))), min(cols, int(np.ceil(cc.max())) + 1)
    if r1 <= r0 or c1 <= c0:
        return np.zeros((0, 2), dtype=np.int64)
    r, c = np.mgrid[r0:r1, c0:c1]
    x, y = transform @ (c + 0.5, r + 0.5)
    inside = shapely.intersects_xy(patch, x, y)
    return np.column_stack([r[inside], c[inside]]).astype(np.int64)


def cell_runs(cells: np.ndarray) -> list[list[int]]:
    """Grid cells (row, col; K × 2) as row runs [row, first col, last col + 1], row-major."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if not len(cells):
        return []
    cells = cells[np.lexsort((cells[:, 1], cells[:, 0]))]
    r, c = cells[:, 0], cells[:, 1]
    brk = np.flatnonzero((np.diff(r) != 0) | (np.diff(c) != 1)) + 1
    starts, stops = np.r_[0, brk], np.r_[brk, len(cells)]
    return [[int(r[a]), int(c[a]), int(c[b - 1]) + 1] for a, b in zip(starts, stops)]


def cells_of_runs(runs: list[list[int]]) -> np.ndarray:
    """The inverse of :func:`cell_runs`."""
    rows = [np.column_stack([np.full(c1 - c0, r), np.arange(c0, c1)]) for r, c0, c1 in runs]
    return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 2), dtype=np.int64)
