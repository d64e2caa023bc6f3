"""Boxed-in stands: the RRT-Connect fallback of a leg RRT* did not solve, and the global
planner's re-plan at the next-ranked θ when a leg stays undrivable (docs/navigation.md)."""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import shapely
from shapely.geometry import box

from planning.navigation import NavigationConfig, map_from_geometry, plan_leg
from planning.navigation.check import recheck_states, resample
from planning.workspace import footprint_half_extents, footprint_polygon
from sitemap.machine import MachineProfile

M = MachineProfile()
HL, HW = footprint_half_extents(M, margin=True)
RHO = 4.0  # the machine's turning radius


def _drive(pose: tuple[float, float, float], moves: list[tuple[float, float]], step: float = 0.05) -> np.ndarray:
    """States along a car path from ``pose``: each move (signed length m, curvature 1/m),
    integrated exactly (arcs of a circle, straight lines)."""
    x, y, a = pose
    out = [(x, y, a)]
    for length, k in moves:
        n = max(1, int(math.ceil(abs(length) / step)))
        ds = length / n
        for _ in range(n):
            if k == 0:
                x, y = x + ds * math.cos(a), y + ds * math.sin(a)
            else:
                a1 = a + ds * k
                x, y = x + (math.sin(a1) - math.sin(a)) / k, y - (math.cos(a1) - math.cos(a)) / k
                a = a1
            out.append((x, y, a))
    return np.array(out)


def _pocket() -> tuple[np.ndarray, shapely.Geometry, object]:
    """A stand whose only way out is a three-point turn: the free ground is what the
    footprint (with margin) sweeps along that turn, 0.5 m wider; the rest is blocked.
    The known path is the truth that a path exists."""
    arc = math.pi / 3 * RHO  # 60° of the 4 m circle
    path = _drive((0.0, 0.0, 0.0), [(2.0, 0.0), (arc, 1 / RHO), (-arc, -1 / RHO), (arc, 1 / RHO)])
    swept = shapely.union_all([footprint_polygon(M, x, y, a) for x, y, a in path[::2]] + [footprint_polygon(M, *path[-1])])
    world = box(-20, -20, 25, 25)
    blocked = world.difference(swept.buffer(0.5))
    return path, blocked, map_from_geometry(world.bounds, 0.1, obstacles=blocked)


def test_a_boxed_in_stand_leaves_by_the_rrt_connect_fallback_and_every_state_is_valid():
    path, blocked, nav = _pocket()
    start, goal = tuple(path[0]), tuple(path[-1])
    assert abs(goal[2] - math.pi) < 1e-6 and not any(footprint_polygon(M, *p).buffer(-1e-6).intersects(blocked) for p in path[::10])  # turned round, inside
    # RRT* with a budget too small for the passage: the fallback's leg.
    cfg = NavigationConfig(trials=1, max_iterations=10, connect_trials=3)
    res = plan_leg(nav, start, goal, M, cfg)
    assert res.solved and res.method == "rrtconnect", res.reason
    dense = resample(res.states, 0.05)
    hits = [footprint_polygon(M, x, y, a).buffer(-1e-6).intersects(blocked) for x, y, a in dense]
    assert not any(hits)  # shapely, against the polygons: inside the pocket throughout
    assert recheck_states(res.states, nav, None, M, 0.15).invalid == 0
    assert res.length_m >= res.reeds_shepp_m - 1e-9
    # Without the fallback the same budget finds nothing, and says how it searched.
    res0 = plan_leg(nav, start, goal, M, cfg.model_copy(update={"connect_trials": 0}))
    assert not res0.solved and "RRT-Connect" not in res0.reason


# -- the global planner's re-plan when a leg stays undrivable ------------------------------------------


@functools.cache
def _planned(thetas: tuple[float, ...] = ()):
    from planning.config import PlannerConfig
    from planning.coverage.planner import plan_areas

    dig = shapely.Polygon([(0, 0), (18, 0), (18, 9), (7, 14), (0, 9)])  # no θ ties: a ranked list of distinct orientations
    return plan_areas(dig, M, PlannerConfig(), thetas={0: list(thetas)} if thetas else None)


def _site_plan(thetas: dict[int, list[float]] | None = None):
    """The global planner on a small site; each θ planned once (it is deterministic), a copy each call."""
    return copy.deepcopy(_planned(tuple(thetas[0]) if thetas else ()))


def _poses(plan) -> np.ndarray:
    return np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])


def test_a_plan_whose_legs_all_drive_ships_as_planned_and_a_boxed_in_one_at_the_next_theta():
    from planning.coverage.leg_feedback import plan_checked

    first = _site_plan()
    ranked = first.theta_rankings[0]
    assert len(ranked) >= 2 and ranked[0] == first.areas[0].theta
    calls = []
    same = plan_checked(_site_plan, lambda p: calls.append(p) or [])
    assert len(calls) == 1 and np.array_equal(_poses(same), _poses(first))  # bit-identical, one check
    assert "undrivable_legs" not in same.metrics.extra
    # A check that finds the best θ's plan boxing in a stand (leg 3 -> 4): the next-ranked θ ships.
    boxed = plan_checked(_site_plan, lambda p: [3] if p.areas[0].theta == ranked[0] else [])
    assert boxed.areas[0].theta == ranked[1]
    fb = boxed.metrics.extra
    assert fb["undrivable_legs_first"] == 1 and fb["undrivable_legs"] == 0 and fb["replans"] == 1 and fb["replan_cpu_s"] >= 0
    assert not any("no drivable path" in w for w in boxed.warnings)
    # Boxed in at every θ tried: the plan with the fewest undrivable legs, with a warning.
    worst = plan_checked(_site_plan, lambda p: [1, 2] if p.areas[0].theta == ranked[0] else [5], alternatives=1)
    assert worst.areas[0].theta == ranked[1] and worst.metrics.extra["undrivable_legs"] == 1
    assert any("no drivable path for leg(s) 5 -> 6 at any of the 2 best orientations" in w for w in worst.warnings)
