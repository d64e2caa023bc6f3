"""Navigation on benchmark sites: every leg of a plan, with the ground dug before it marked.

A benchmark site is polygons (dig area, obstacles, map extent); its occupancy map is
rasterised at ``RESOLUTION_M`` (every cell an obstacle touches is blocked). Each
solved leg is re-checked independently with shapely footprints at 0.05 m steps
(:mod:`planning.navigation.check`), against the polygons themselves.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from typing import Any

import numpy as np
from affine import Affine

from planning.bench.datasets import BenchSite
from planning.navigation import NavigationConfig, map_from_geometry, plan_legs
from planning.navigation.check import Recheck, recheck_states
from planning.navigation.planner import plan_leg
from planning.plan import Area, BasePose, Plan
from sitemap.machine import MachineProfile

RESOLUTION_M = 0.1
PAD_M = 20.0  # unbounded sites (Foundations): the map is the dig area's box grown by this


def site_map(site: BenchSite):
    x0, y0, x1, y1 = site.dig.bounds if site.map_extent is None else site.map_extent.bounds
    if site.map_extent is None:
        x0, y0, x1, y1 = x0 - PAD_M, y0 - PAD_M, x1 + PAD_M, y1 + PAD_M
    return map_from_geometry((x0, y0, x1, y1), RESOLUTION_M, obstacles=site.obstacles, extent=site.map_extent)


def _plan(site: BenchSite, poses: np.ndarray, machine: MachineProfile) -> Plan:
    plan = Plan(site.crs, Affine.identity(), (1, 1), machine, areas=[Area(0, site.dig, 0.0, 0.0)])
    plan.base_poses = [BasePose(i, float(x), float(y), float(a), 0, 0, 0) for i, (x, y, a) in enumerate(poses)]
    return plan


def navigate_poses(site: BenchSite, poses: np.ndarray, machine: MachineProfile, cfg: NavigationConfig | None = None) -> dict[str, Any]:
    """Plan and re-check every leg of ``poses`` (N × 3, execution order) on ``site``."""
    cfg = cfg or NavigationConfig()
    if len(poses) < 2:
        return {"legs": 0, "solved": 0, "invalid_states": 0, "checked_states": 0, "per_leg": []}
    nav = site_map(site)
    plan = _plan(site, poses, machine)
    checked = Recheck()
    rows: list[dict[str, Any]] = []

    def on_leg(leg) -> None:
        nonlocal checked
        r = leg.result
        rc = recheck_states(r.states, nav, leg.dug, machine, leg.dug_tolerance_m, dug_core=leg.dug_core) if r.solved else Recheck()
        checked += rc
        rows.append(
            {
                "from": leg.from_index,
                "to": leg.to_index,
                "solved": r.solved,
                "method": r.method,
                "trials": r.trials,
                "iterations": r.iterations,
                "time_capped": r.time_capped,
                "time_s": r.time_s,
                "cpu_s": r.cpu_s,
                "length_m": r.length_m,
                "cost": r.cost,
                "reeds_shepp_m": r.reeds_shepp_m,
                "invalid_states": rc.invalid,
                "reason": r.reason,
            }
        )

    plan_legs(plan, nav, cfg, on_leg=on_leg)
    return {
        "legs": len(rows),
        "solved": sum(r["solved"] for r in rows),
        "invalid_states": checked.invalid,
        "checked_states": checked.states,
        "per_leg": rows,
    }


def summarize_navigation(results: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The ``navigation`` block of a benchmark result: over every leg of every planned site."""
    legs = [leg for r in results for leg in (r.get("navigation") or {}).get("per_leg", [])]
    if not any("navigation" in r for r in results):
        return None
    times = [leg["time_s"] for leg in legs]
    cpus = [leg["cpu_s"] for leg in legs if leg.get("cpu_s") is not None]
    ratios = [leg["length_m"] / leg["reeds_shepp_m"] for leg in legs if leg["solved"] and leg["reeds_shepp_m"]]
    rrt = [leg for leg in legs if leg["method"] == "rrtstar"]
    failures = [
        {"site": r["id"], "from": leg["from"], "to": leg["to"], "reason": leg["reason"]}
        for r in results
        for leg in (r.get("navigation") or {}).get("per_leg", [])
        if not leg["solved"]
    ]
    return {
        "sites": sum("navigation" in r for r in results),
        "legs": len(legs),
        "leg_success_rate": (sum(leg["solved"] for leg in legs) / len(legs)) if legs else None,
        "invalid_states": int(sum((r.get("navigation") or {}).get("invalid_states", 0) for r in results)),
        "checked_states": int(sum((r.get("navigation") or {}).get("checked_states", 0) for r in results)),
        "plan_time_s": {"median": statistics.median(times) if times else None, "max": max(times) if times else None, "total": sum(times)},
        # CPU time of the worker: on a shared machine the wall clock measures the load too.
        "plan_cpu_s": {"median": statistics.median(cpus) if cpus else None, "max": max(cpus) if cpus else None},
        "time_capped_legs": sum(bool(leg.get("time_capped")) for leg in legs),
        "length_over_reeds_shepp": {"median": statistics.median(ratios) if ratios else None, "max": max(ratios) if ratios else None},
        "direct_legs": sum(leg["method"] == "direct" for leg in legs),
        "rrtstar_legs": len(rrt),
        "rrtstar_plan_time_s": {"median": statistics.median([x["time_s"] for x in rrt]) if rrt else None},
        "rrtstar_length_over_reeds_shepp": {
            "median": statistics.median([x["length_m"] / x["reeds_shepp_m"] for x in rrt if x["solved"]]) if any(x["solved"] for x in rrt) else None
        },
        "rrtconnect_legs": sum(leg["method"] == "rrtconnect" for leg in legs),
        "rrtconnect_length_over_reeds_shepp": {
            "median": statistics.median([x["length_m"] / x["reeds_shepp_m"] for x in legs if x["method"] == "rrtconnect" and x["reeds_shepp_m"]])
            if any(x["method"] == "rrtconnect" for x in legs)
            else None
        },
        "leg_feedback": _feedback_summary(results),
        "failures": failures,
    }


def _count(v: Any) -> int:
    return len(v) if isinstance(v, list) else int(v or 0)


def _feedback_summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The re-plans of sites whose first plan had undrivable legs (planning.coverage.leg_feedback)."""
    fb = [r["leg_feedback"] for r in results if r.get("leg_feedback")]
    cpu = [f.get("cpu_s_total", 0.0) for f in fb]
    return {
        "sites": len(fb),
        "undrivable_legs_first": sum(_count(f.get("undrivable_legs_first")) for f in fb),
        "undrivable_legs_shipped": sum(_count(f.get("undrivable_legs")) for f in fb),
        "replans": sum(_count(f.get("replans", f.get("tried"))) for f in fb),
        "cpu_s": {"total": sum(cpu), "median": statistics.median(cpu) if cpu else None, "max": max(cpu) if cpu else None},
    }


def reference_run(site: BenchSite, poses: np.ndarray, machine: MachineProfile, i: int, budget_s: float = 20.0) -> dict[str, Any]:
    """Leg ``i`` -> ``i + 1`` again with one long RRT* run (``budget_s`` of CPU time, no convergence stop)."""
    from planning.dig_order.plan import dug_before
    from planning.navigation.planner import leg_bounds

    cfg = NavigationConfig(trials=1, max_iterations=10**9, converge_rel=0.0, converge_iterations=10**9, time_budget_s=budget_s, direct_first=False)
    nav = site_map(site)
    plan = _plan(site, poses, machine)
    start, goal = tuple(poses[i]), tuple(poses[i + 1])
    leg_nav = nav.crop(leg_bounds(start, goal, machine, cfg)).with_dug(dug_before(plan, i + 1), cfg.dug_tolerance_m)
    r = plan_leg(leg_nav, start, goal, machine, cfg)
    return {"solved": r.solved, "length_m": r.length_m, "cost": r.cost, "time_s": r.time_s}


def reference_ratios(
    summary: dict[str, Any], sites: list[BenchSite], machine: MachineProfile, k: int, poses_of: Callable[[BenchSite], Any], budget_s: float = 20.0
) -> dict[str, Any]:
    """Lengths and costs of ``k`` RRT* legs (spread over the sites, in file order) over a
    ``budget_s`` reference run of the same planner on the same leg. ``poses_of(site)``
    gives the site's base poses again (the benchmark runner's planner; passed in so this
    module does not import the runner that imports it)."""
    by_id = {s.id: s for s in sites}
    picks = []
    for r in summary["per_site"]:
        for leg in (r.get("navigation") or {}).get("per_leg", []):
            if leg["method"] == "rrtstar" and leg["solved"] and r["id"] in by_id:
                picks.append((r, leg))
    if len(picks) > k:
        step = len(picks) / k
        picks = [picks[int(i * step)] for i in range(k)]
    rows = []
    for r, leg in picks:
        site = by_id[r["id"]]
        poses = poses_of(site)
        ref = reference_run(site, poses, machine, leg["from"], budget_s)
        rows.append(
            {
                "site": r["id"],
                "from": leg["from"],
                "length_m": leg["length_m"],
                "cost": leg["cost"],
                "ref_length_m": ref["length_m"],
                "ref_cost": ref["cost"],
                "ref_solved": ref["solved"],
                "length_ratio": (leg["length_m"] / ref["length_m"]) if ref["solved"] else None,
                "cost_ratio": (leg["cost"] / ref["cost"]) if ref["solved"] else None,
            }
        )
    lr = [x["length_ratio"] for x in rows if x["length_ratio"] is not None]
    cr = [x["cost_ratio"] for x in rows if x["cost_ratio"] is not None]
    return {
        "budget_s": budget_s,
        "legs": len(rows),
        "length_ratio": {"median": statistics.median(lr) if lr else None, "max": max(lr) if lr else None},
        "cost_ratio": {"median": statistics.median(cr) if cr else None, "max": max(cr) if cr else None},
        "per_leg": rows,
    }


__all__ = ["navigate_poses", "reference_ratios", "reference_run", "site_map", "summarize_navigation"]
