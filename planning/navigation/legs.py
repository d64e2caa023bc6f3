"""Every leg of a plan: consecutive base poses, each on the map with the ground dug before it.

Leg ``i`` drives from base pose ``i`` to ``i + 1`` after stand ``i`` has dug; the
ground it must not drive over is :func:`dug_before` ``(plan, i + 1)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import shapely
from shapely.geometry import box
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from planning.navigation.config import NavigationConfig
from planning.navigation.occupancy import NavigationMap
from planning.navigation.planner import DIRECT_BLOCKED, LegResult, leg_bounds, plan_leg, seed_ompl
from planning.plan import Plan
from planning.workspace import dig_zone_polygon

_ZONES: dict[int, tuple[Plan, list[BaseGeometry], BaseGeometry | None, shapely.STRtree]] = {}


def _zones(plan: Plan) -> tuple[list[BaseGeometry], BaseGeometry | None, shapely.STRtree]:
    """Every stand's dig zones and the plan's dig areas, built once per plan object."""
    hit = _ZONES.get(id(plan))
    if hit is None or hit[0] is not plan or len(hit[1]) != len(plan.base_poses):
        zones = [dig_zone_polygon(plan.machine, p.x, p.y, p.yaw) for p in plan.base_poses]
        areas = unary_union([a.polygon for a in plan.areas]) if plan.areas else None
        _ZONES.clear()  # one plan at a time: no growth over a benchmark
        hit = _ZONES[id(plan)] = (plan, zones, areas, shapely.STRtree(zones))
    return hit[1], hit[2], hit[3]


def dug_before(plan: Plan, pose_index: int, within: tuple[float, float, float, float] | None = None) -> BaseGeometry | None:
    """The ground dug before base pose ``pose_index`` stands: the dig areas within reach
    of an earlier stand that no stand from ``pose_index`` on reaches (a patch is dug
    by the last stand whose dig zones reach it - the reading of the final dug-ground
    audit, ``planning.coverage.dug_ground``). ``within``: only this box is needed."""
    zones, areas, tree = _zones(plan)
    idx = range(len(zones)) if within is None else sorted(int(i) for i in tree.query(box(*within)))
    before = [zones[i] for i in idx if i < pose_index]
    if not before:
        return None
    later = [zones[i] for i in idx if i >= pose_index]
    dug = unary_union(before)
    if areas is not None:
        dug = dug.intersection(areas if within is None else areas.intersection(box(*within)))
    if later and not dug.is_empty:
        dug = dug.difference(unary_union(later))
    return None if dug.is_empty else dug


@dataclass
class Leg:
    """Leg ``from_index`` -> ``to_index`` and its result."""

    from_index: int
    to_index: int
    result: LegResult
    dug: BaseGeometry | None = field(default=None, repr=False)
    dug_core: BaseGeometry | None = field(default=None, repr=False)  # eroded by the leg map's tolerance
    dug_tolerance_m: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"from": int(self.from_index), "to": int(self.to_index), **self.result.as_dict()}


def plan_legs(
    plan: Plan,
    nav: NavigationMap,
    cfg: NavigationConfig | None = None,
    on_leg: Callable[[Leg], None] | None = None,
    dug_fn: Callable[..., BaseGeometry | None] = dug_before,
) -> list[Leg]:
    """Plan every leg between consecutive base poses of ``plan`` on the static map ``nav``."""
    cfg = cfg or NavigationConfig()
    seed_ompl(cfg.seed)
    legs: list[Leg] = []
    poses = plan.base_poses
    for i in range(len(poses) - 1):
        a, b = poses[i], poses[i + 1]
        start, goal = (a.x, a.y, a.yaw), (b.x, b.y, b.yaw)
        t0 = time.perf_counter()
        dug = dug_fn(plan, i + 1, leg_bounds(start, goal, plan.machine, cfg)) if dug_fn is dug_before else dug_fn(plan, i + 1)
        res = None
        if cfg.direct_first:
            # Most legs back up along a lane: the direct curve on a small map settles them.
            leg_nav = nav.crop(leg_bounds(start, goal, plan.machine, cfg, cfg.direct_margin_m)).with_dug(dug, cfg.dug_tolerance_m)
            res = plan_leg(leg_nav, start, goal, plan.machine, cfg, rrt=False)
        if res is None or (not res.solved and res.reason == DIRECT_BLOCKED):
            leg_nav = nav.crop(leg_bounds(start, goal, plan.machine, cfg)).with_dug(dug, cfg.dug_tolerance_m)
            res = plan_leg(leg_nav, start, goal, plan.machine, cfg)
        res.time_s = time.perf_counter() - t0  # with the leg's map
        leg = Leg(a.index, b.index, res, dug, leg_nav.dug_core, leg_nav.dug_tolerance_m)
        legs.append(leg)
        if on_leg:
            on_leg(leg)
    return legs
