"""The fallback of a leg RRT* did not solve: OMPL's bidirectional ``RRTConnect``.

A stand boxed in between the building, the map's edge and the ground dug before it
leaves through a narrow, many-cusp manoeuvre. RRT* grows one tree from the start and
spends its samples rewiring it; the goal's few reachable states are rarely sampled.
RRT-Connect grows a tree from each stand and joins them, which finds such passages in
a fraction of a second where ten RRT* trials found none (docs/navigation.md). Its path
is feasible, not optimal: OMPL's path simplifier shortens it, and it is used only for
the legs RRT* failed, so every leg RRT* solves keeps its path.

The stop condition counts validity checks, not time, so a trial is the same on any
machine; the CPU-time cap of the RRT* trials is the safety net here too.
"""

from __future__ import annotations

import time
from typing import Any

from planning.navigation.config import NavigationConfig
from planning.navigation.rrtstar import Trial, problem


def connect_trial(setup: Any, cfg: NavigationConfig) -> Trial:
    """One RRT-Connect run on ``setup`` (a ``planner._Setup``) until a path joins the
    stands, ``connect_checks`` validity checks were spent, or the CPU cap fires;
    the path simplified (``Trial.iterations`` counts the validity checks)."""
    from ompl import base as ob
    from ompl import geometric as og

    pdef, obj = problem(setup)
    planner = og.RRTConnect(setup.si)
    planner.setRange(cfg.connect_range_m)
    planner.setProblemDefinition(pdef)
    planner.setup()
    check = setup.check
    c0, t0 = check.calls, time.thread_time()
    capped = [False]
    idle = [0, c0]  # stop calls without a validity check since the last, the check count then

    def stop(check: Any = check, c0: int = c0, t0: float = t0, capped: list = capped, idle: list = idle) -> bool:
        if time.thread_time() - t0 > cfg.time_budget_s:
            capped[0] = True
            return True
        # RRT-Connect sleeps while it waits for a valid goal state (none comes: OMPL
        # samples a single goal once); neither checks nor CPU time count up then.
        idle[0] = idle[0] + 1 if check.calls == idle[1] else 0
        idle[1] = check.calls
        return check.calls - c0 >= cfg.connect_checks or idle[0] > 1000

    planner.solve(ob.PlannerTerminationCondition(stop))
    spent = check.calls - c0
    if not pdef.hasExactSolution():
        return Trial(None, spent, capped[0])
    path = pdef.getSolutionPath()
    simp = og.PathSimplifier(setup.si, pdef.getGoal(), obj)
    # A joined pair of trees zig-zags: dropping vertices whose neighbours connect
    # directly removes most of the detour. (OMPL's rope shortcut and B-spline smoothing
    # subdivide the path: minutes of Python validity calls on a long leg.)
    simp.reduceVertices(path)
    simp.collapseCloseVertices(path)
    simp.reduceVertices(path)
    return Trial([setup.space.cloneState(path.getState(i)) for i in range(path.getStateCount())], check.calls - c0, capped[0])
