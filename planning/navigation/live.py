"""The call for the execution stack: one leg on a live occupancy grid.

    from planning.navigation import plan_leg_on_grid
    res = plan_leg_on_grid(occupied, transform, start=(x, y, yaw), goal=(x, y, yaw))

``occupied`` is a 2-D array (rows × cols, row 0 north; nonzero = the machine may not
put its footprint there: obstacles, piles, no-go), ``transform`` the grid's affine
(``affine.Affine``, cell top-left corners, north up; or ``(x0, y_top, resolution)``).
``dug`` (optional, same grid) marks dug ground, which the footprint without its
safety margin must stay off and the eq. 9 cost keeps the path away from.
"""

from __future__ import annotations

import numpy as np
from affine import Affine
from shapely.geometry import box

from planning.navigation.config import NavigationConfig
from planning.navigation.occupancy import NavigationMap
from planning.navigation.planner import LegResult, plan_leg
from sitemap.errors import SitemapError
from sitemap.machine import MachineProfile


def plan_leg_on_grid(
    occupied: np.ndarray,
    transform: Affine | tuple[float, float, float],
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    machine: MachineProfile | None = None,
    cfg: NavigationConfig | None = None,
    dug: np.ndarray | None = None,
) -> LegResult:
    occ = np.asarray(occupied)
    if occ.ndim != 2 or occ.size == 0:
        raise SitemapError(f"occupancy grid must be a non-empty 2-D array, got shape {occ.shape}")
    if not isinstance(transform, Affine):
        x0, y1, res = (float(v) for v in transform)
        transform = Affine(res, 0.0, x0, 0.0, -res, y1)
    if not (transform.a > 0 and transform.e < 0 and transform.b == 0 and transform.d == 0):
        raise SitemapError("occupancy grid transform must be north-up with square cells")
    cfg = cfg or NavigationConfig()
    rows, cols = occ.shape
    extent = box(transform.c, transform.f + transform.e * rows, transform.c + transform.a * cols, transform.f)
    blocked = np.nan_to_num(occ.astype(np.float64), nan=1.0) != 0  # unknown = occupied
    d = np.zeros(occ.shape, dtype=bool)
    if dug is not None:
        d = np.asarray(dug).astype(bool)
        if d.shape != occ.shape:
            raise SitemapError(f"dug grid has shape {d.shape}, the occupancy grid {occ.shape}")
    nav = NavigationMap(transform, (rows, cols), blocked, d, extent, dug_tolerance_m=0.0)
    return plan_leg(nav, start, goal, machine, cfg)
