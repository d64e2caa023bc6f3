"""One RRT* trial of a leg (OMPL's ``RRTstar`` over the leg's Reeds–Shepp state space).

The stop condition counts iterations, so a trial is the same on a quiet and on a loaded
machine: ``max_iterations``, or cost convergence once the tree reaches the goal (RRT*
hands its solution to the problem definition only when it stops, so convergence reads
the planner's best cost). A CPU-time cap is the safety net, reported when it fires.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from planning.navigation.config import NavigationConfig


@dataclass
class Trial:
    waypoints: list | None  # the simplified path, None without an exact solution
    iterations: int
    time_capped: bool


def problem(setup: Any) -> tuple[Any, Any]:
    """The leg's OMPL problem definition (start, goal, eq. 9 objective) and its objective."""
    from ompl import base as ob

    pdef = ob.ProblemDefinition(setup.si)
    pdef.setStartAndGoalStates(setup.start, setup.goal)
    obj = setup.objective()
    pdef.setOptimizationObjective(obj)
    return pdef, obj


def rrtstar_trial(setup: Any, cfg: NavigationConfig) -> Trial:
    """One RRT* run under the trial's stop condition: ``max_iterations``, or cost
    convergence once an exact solution exists (both count iterations, so a run is the
    same on any machine), or the CPU-time safety cap ``time_budget_s``."""
    from ompl import base as ob
    from ompl import geometric as og

    pdef, obj = problem(setup)
    planner = og.RRTstar(setup.si)
    planner.setRange(cfg.range_m)
    planner.setKNearest(cfg.k_nearest)
    planner.setProblemDefinition(pdef)
    planner.setup()
    # The safety cap counts this thread's CPU time: on a loaded machine the wall clock
    # runs many times faster than the planner does.
    t_trial = time.thread_time()
    history: list[tuple[int, float]] = []
    capped = [False]

    # OMPL calls this with no arguments; the defaults bind this trial's objects.
    def stop(planner: Any = planner, pdef: Any = pdef, t_trial: float = t_trial, history: list = history, capped: list = capped) -> bool:
        it = planner.numIterations()
        if it >= cfg.max_iterations:
            return True
        if time.thread_time() - t_trial > cfg.time_budget_s:
            capped[0] = True
            return True
        # RRT* hands its solution to the problem definition only when it stops; its best
        # cost is finite once the tree reaches the goal.
        if it % 50 == 0 and math.isfinite(c := float(planner.bestCost().value())):
            if not history or history[-1][0] != it:
                history.append((it, c))
            old = [h for h in history if h[0] <= it - cfg.converge_iterations]
            if old and old[-1][1] - c <= cfg.converge_rel * c:
                return True
        return False

    planner.solve(ob.PlannerTerminationCondition(stop))
    iterations = int(planner.numIterations())
    if not pdef.hasExactSolution():
        return Trial(None, iterations, capped[0])
    path = pdef.getSolutionPath()
    simp = og.PathSimplifier(setup.si, pdef.getGoal(), obj)
    # reduceVertices only: OMPL's other shortcutters subdivide the path and cost
    # thousands of Python validity calls for little length.
    simp.reduceVertices(path)
    return Trial([setup.space.cloneState(path.getState(i)) for i in range(path.getStateCount())], iterations, capped[0])
