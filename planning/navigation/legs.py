"""Every leg of a plan: consecutive base poses, each on the map with the ground dug before it.

Leg ``i`` drives from base pose ``i`` to ``i + 1`` after stand ``i`` has dug; the
ground it must not drive over is ``planning.dig_order.dug_before(plan, i + 1)``, the
union of the dig patches (``BasePose.dig_patch``) of poses ``0 .. i``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import shapely
from shapely.geometry.base import BaseGeometry

from planning.dig_order.plan import compute_patches, dig_patches, dug_before
from planning.navigation.config import NavigationConfig
from planning.navigation.occupancy import NavigationMap
from planning.navigation.planner import DIRECT_BLOCKED, LegResult, leg_bounds, plan_leg
from planning.plan import Plan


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


class _DugNear:
    """``dug_before(plan, i)`` clipped to a leg's box, from the patches near the box only
    (the same union, restricted: the whole dug-before region costs a union over every
    earlier patch per leg, most of them far from it)."""

    def __init__(self, plan: Plan) -> None:
        self.patches = dig_patches(plan)
        self.tree = shapely.STRtree(self.patches)

    def __call__(self, i: int, bounds: tuple[float, float, float, float]) -> BaseGeometry | None:
        near = [self.patches[j] for j in sorted(int(k) for k in self.tree.query(shapely.box(*bounds))) if j < i]
        near = [g for g in near if not g.is_empty]
        if not near:
            return None
        dug = shapely.clip_by_rect(shapely.union_all(near), *bounds)
        return None if dug.is_empty else dug


def plan_legs(
    plan: Plan,
    nav: NavigationMap,
    cfg: NavigationConfig | None = None,
    on_leg: Callable[[Leg], None] | None = None,
    dug_fn: Callable[..., BaseGeometry | None] = dug_before,
) -> list[Leg]:
    """Plan every leg between consecutive base poses of ``plan`` on the static map ``nav``.

    ``dug_fn(plan, i)``: the ground dug before pose ``i`` (default
    ``planning.dig_order.dug_before``). Poses without a ``dig_patch`` (a plan from
    another planner) get theirs computed once here, as ``dug_before`` would on every call.
    """
    cfg = cfg or NavigationConfig()
    legs: list[Leg] = []
    poses = plan.base_poses
    near = None
    if dug_fn is dug_before and len(poses) > 1:
        if any(p.dig_patch is None for p in poses):
            for p, g in zip(poses, compute_patches(plan)):
                p.dig_patch = g
        near = _DugNear(plan)
    for i in range(len(poses) - 1):
        a, b = poses[i], poses[i + 1]
        start, goal = (a.x, a.y, a.yaw), (b.x, b.y, b.yaw)
        t0, c0 = time.perf_counter(), time.thread_time()
        box = leg_bounds(start, goal, plan.machine, cfg)  # the leg's neighbourhood
        if near is not None:
            dug = near(i + 1, box)
        else:
            dug = dug_fn(plan, i + 1)
            if dug is not None and not dug.is_empty:
                dug = shapely.clip_by_rect(dug, *box)
        res = None
        if cfg.direct_first:
            # Most legs back up along a lane: the direct curve on a small map settles them.
            leg_nav = nav.crop(leg_bounds(start, goal, plan.machine, cfg, cfg.direct_margin_m)).with_dug(dug, cfg.dug_tolerance_m)
            res = plan_leg(leg_nav, start, goal, plan.machine, cfg, rrt=False)
        if res is None or (not res.solved and res.reason == DIRECT_BLOCKED):
            leg_nav = nav.crop(leg_bounds(start, goal, plan.machine, cfg)).with_dug(dug, cfg.dug_tolerance_m)
            res = plan_leg(leg_nav, start, goal, plan.machine, cfg)
        res.time_s = time.perf_counter() - t0  # with the leg's map
        res.cpu_s = time.thread_time() - c0
        leg = Leg(a.index, b.index, res, dug, leg_nav.dug_core, leg_nav.dug_tolerance_m)
        legs.append(leg)
        if on_leg:
            on_leg(leg)
    return legs
