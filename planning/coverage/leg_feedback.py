"""Navigation feedback into the global planner: a plan with a leg no path drives is
planned again at the θ search's next-ranked orientations.

The global planner orders the stands for coverage and the dig order; whether the
machine can drive between consecutive stands once the ground dug before them is
gone is the navigation planner's question (planning.navigation). A stand squeezed
between an obstacle, the map's edge and that dug ground is boxed in: no path reaches
it however long the navigation planner searches. Another orientation θ gives other
cells, lanes and order, so the check is passed in as a function of the plan (the
coverage stages never import the navigation planner) and the plan with the fewest
undrivable legs is shipped. A plan whose legs all drive is returned as planned: on
such sites the check costs the navigation run the plan stage makes anyway.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from planning.coverage import PlanningInfeasible
from planning.plan import Plan

# The legs i -> i + 1 (by the index i of their first pose) that no path drives.
LegCheck = Callable[[Plan], Sequence[int]]


def plan_checked(plan_fn: Callable[..., Plan], check: LegCheck, alternatives: int = 2) -> Plan:
    """``plan_fn()`` (the global planner), or, when ``check`` finds undrivable legs in
    it, the first of ``plan_fn(thetas=...)`` at the areas' next ``alternatives``
    ranked θ with fewer of them (all, ideally). The shipped plan's ``metrics.extra``
    says how many legs were undrivable first and are now, how many re-plans ran and
    their CPU time (plan.json's metrics are numbers); ``plan.warnings`` names the legs left."""
    plan = plan_fn()
    bad = list(check(plan))
    if not bad:
        return plan
    c0 = time.process_time()
    best, best_bad = plan, bad
    tried: list[int] = []  # the ranks re-planned
    for k in range(1, alternatives + 1):
        thetas = {i: [r[k]] for i, r in plan.theta_rankings.items() if len(r) > k}
        if not thetas:
            break
        try:
            alt = plan_fn(thetas=thetas)
        except PlanningInfeasible:  # that θ does not plan with the other areas: the next
            tried.append(k)
            continue
        alt_bad = list(check(alt))
        tried.append(k)
        if len(alt_bad) < len(best_bad):
            best, best_bad = alt, alt_bad
        if not best_bad:
            break
    best.metrics.extra.update(undrivable_legs_first=len(bad), undrivable_legs=len(best_bad), replans=len(tried), replan_cpu_s=time.process_time() - c0)
    if best_bad:
        legs = ", ".join(f"{i} -> {i + 1}" for i in best_bad)
        best.warnings.append(f"no drivable path for leg(s) {legs} at any of the {len(tried) + 1} best orientations tried")
    return best


__all__ = ["LegCheck", "plan_checked"]
