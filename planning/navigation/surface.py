"""Legs on a simulated surface: the soil piles and dug ground of the elevation after a pose.

``sitemap excavate --paths`` runs the local planner's soil simulation pose by pose;
after pose ``i`` has dug and dumped, the leg ``i -> i + 1`` is planned again on the
surface the machine then drives on (the issue's "simulated surface of `sitemap
excavate`"), instead of the global plan's dug-before polygons:

* a **pile**: a cell raised above the site's elevation by more than ``pile_height_m``
  is blocked (checked with the footprint and its margin, like an obstacle);
* **dug ground**: a cell lowered by more than ``dug_depth_m``; the cells' squares are
  the leg's dug region (the footprint may reach ``dug_tolerance_m`` into it, as with
  the plan's regions).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from rasterio import features

from planning.navigation.check import Recheck, recheck_states
from planning.navigation.config import NavigationConfig
from planning.navigation.legs import Leg
from planning.navigation.occupancy import NavigationMap
from planning.navigation.planner import leg_bounds, plan_leg, seed_ompl
from sitemap.machine import MachineProfile


def surface_leg_map(nav: NavigationMap, rise: np.ndarray, cfg: NavigationConfig) -> NavigationMap:
    """``nav`` (a crop of the site's static map) with the piles and dug ground of ``rise``
    (elevation minus the site's elevation, on ``nav``'s grid; NaN: no change known)."""
    if rise.shape != nav.shape:
        raise ValueError(f"surface window {rise.shape} does not match the map {nav.shape}")
    with np.errstate(invalid="ignore"):
        pile = np.nan_to_num(rise, nan=0.0) > cfg.pile_height_m
        dug = np.nan_to_num(rise, nan=0.0) < -cfg.dug_depth_m
    out = nav
    if pile.any():
        # A map with vector forms (benchmark sites) gets the piles' squares in them too.
        squares = _squares(pile, nav)
        out = replace(
            nav,
            blocked=nav.blocked | pile,
            blocked_geom=None if nav.blocked_geom is None else shapely.union(nav.blocked_geom, squares),
            blocked_exact=None if nav.blocked_exact is None else shapely.union(nav.blocked_exact, squares),
            _edt={},
        )
    return out.with_dug(_squares(dug, nav) if dug.any() else None, cfg.dug_tolerance_m)


def _squares(mask: np.ndarray, nav: NavigationMap):
    """The cells of ``mask`` as squares (one polygon a connected patch)."""
    return shapely.union_all([shapely.geometry.shape(g) for g, _ in features.shapes(mask.astype(np.uint8), mask=mask, transform=nav.transform)])


@dataclass
class SurfaceLegs:
    """Plans leg ``i -> i + 1`` when :meth:`after_pose` gets the surface after pose ``i``."""

    nav: NavigationMap  # the site's static layers (``map_from_site_grid``)
    elevation0: np.ndarray  # the site's elevation before digging (same grid)
    poses: np.ndarray  # (N, 3) base poses x, y, yaw in execution order
    machine: MachineProfile
    cfg: NavigationConfig = field(default_factory=NavigationConfig)
    legs: list[Leg] = field(default_factory=list)
    checked: Recheck = field(default_factory=Recheck)

    def _window(self, leg_nav: NavigationMap) -> tuple[slice, slice]:
        t, tl = self.nav.transform, leg_nav.transform
        c0 = int(round((tl.c - t.c) / t.a))
        r0 = int(round((tl.f - t.f) / t.e))
        return slice(r0, r0 + leg_nav.shape[0]), slice(c0, c0 + leg_nav.shape[1])

    def after_pose(self, i: int, elevation: np.ndarray) -> Leg | None:
        """Plan (and re-check) the leg from pose ``i`` to ``i + 1`` on ``elevation``; None after the last pose."""
        if i + 1 >= len(self.poses):
            return None
        seed_ompl(self.cfg.seed)
        start, goal = (tuple(float(v) for v in self.poses[i]), tuple(float(v) for v in self.poses[i + 1]))
        leg_nav = self.nav.crop(leg_bounds(start, goal, self.machine, self.cfg))
        rows, cols = self._window(leg_nav)
        with np.errstate(invalid="ignore"):
            rise = np.asarray(elevation[rows, cols], dtype=np.float64) - self.elevation0[rows, cols]
        leg_nav = surface_leg_map(leg_nav, rise, self.cfg)
        res = plan_leg(leg_nav, start, goal, self.machine, self.cfg)
        if res.solved:
            self.checked += recheck_states(res.states, leg_nav, leg_nav.dug_geom, self.machine, leg_nav.dug_tolerance_m, dug_core=leg_nav.dug_core)
        leg = Leg(i, i + 1, res, leg_nav.dug_geom, leg_nav.dug_core, leg_nav.dug_tolerance_m)
        self.legs.append(leg)
        return leg


__all__ = ["SurfaceLegs", "surface_leg_map"]
