"""Step 6: the outer optimisation of the coverage orientation θ per area (eq. 3).

θ and θ + π give the same cells and lanes, so θ is sampled over [0, π) every
``theta_step_deg`` (plus φ and φ + 90°, where rectilinear footprints usually have
their optimum), then refined around the best sample at ``theta_refine_deg``. Each θ
runs the lanes/DP stage (:func:`planning.coverage.theta_plan.evaluate_theta`) and is
scored by the area's objective (:class:`planning.coverage.objective.CoverageObjective`);
infeasible θ are skipped. The best θ plans, in order of J, go through the dig-order
repair (:func:`planning.coverage.repair.verify_dig_order`) until one passes.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from planning.coverage import PlanningInfeasible
from planning.coverage.closing import add_closing_stands, add_coverage_stands
from planning.coverage.repair import SearchState, verify_dig_order
from planning.coverage.theta_plan import AreaContext, LeftCells, ThetaPlan, evaluate_theta, rescored


def candidate_thetas(ctx: AreaContext) -> list[float]:
    cfg = ctx.config
    if not cfg.optimize_orientation:
        return [ctx.phi]
    step = math.radians(cfg.theta_step_deg)
    base = list(np.arange(0.0, math.pi - 1e-9, step))
    return sorted({round(t % math.pi, 10) for t in base + [ctx.phi, ctx.phi + math.pi / 2]})


def optimise_orientation(ctx: AreaContext, thetas: list[float] | None = None) -> ThetaPlan:
    """The best feasible θ for one area; PlanningInfeasible naming area, lane and constraint if none.

    ``thetas``: try only these (a re-plan after the constraints changed: the best θ
    found before usually stays good); the full search runs if none is feasible.
    With ``coverage_stands``, stands for the patches of ground no dig zone reaches
    are added to a plan that passes the dug-ground test
    (:func:`planning.coverage.closing.add_coverage_stands`). The plan comes without
    its candidate patterns (``candidates``/``blockers_after`` empty).
    """
    state = SearchState()
    tp = _search(ctx, state, thetas)
    if ctx.config.coverage_stands and tp.feasible and not tp.warnings:
        pats, extra, added = add_coverage_stands(ctx, tp.patterns)
        if added:
            tp = rescored(ctx, tp, replace(tp.dp, patterns=pats, transitions_m=tp.dp.transitions_m + extra, transition_turns=tp.dp.transition_turns + added))
    if state.left is LeftCells.COLLIDING_OR_DUG:
        msg = (
            f"area {ctx.area_id}: at no orientation do lanes fit every cell without standing on ground dug "
            "before; such cells are left to their neighbours' stands and the gap stands"
        )
        tp = replace(tp, warnings=(*tp.warnings, msg))
    # The stages after the search use the DP's choice only: an area's candidate patterns
    # and dug-cell blockers go now, not when the last area of a city window is planned.
    return replace(tp, candidates=[], blockers_after=[])


def _search(ctx: AreaContext, state: SearchState, thetas: list[float] | None = None) -> ThetaPlan:
    """The best θ plan that passes the dig-order repair (or, failing that, the one with
    the fewest stands on dug ground, with closing stands and a warning)."""
    cfg = ctx.config
    if thetas:
        tried = [evaluate_theta(ctx, t, left=state.left) for t in thetas]
        feasible = [t for t in tried if t.feasible]
        if feasible:
            ranked = sorted(feasible, key=lambda t: (t.J, t.theta))
            for tp in ranked:
                ok = verify_dig_order(ctx, tp, cfg.verify_max_rounds, state)
                if ok is not None:
                    return ok
        return _search(ctx, state)
    leaders = _Leaders(ctx, cfg.verify_max_thetas, cfg.theta_prune_rank)
    # The main axes first: usually the best, so the cut (``leaders.bound``) is tight from
    # the start; the ranking is by (J, θ), so the order changes no plan.
    axes = {round(ctx.phi % math.pi, 10), round((ctx.phi + math.pi / 2) % math.pi, 10)}
    for t in sorted(candidate_thetas(ctx), key=lambda t: (t not in axes, t)):
        leaders.add(evaluate_theta(ctx, t, left=state.left, bound=leaders.bound))
    tried, feasible = leaders.tried, leaders.feasible
    if feasible and cfg.optimize_orientation and cfg.theta_refine_deg > 0:
        # Refine on a grid of theta_refine_deg around the best coarse θ (a halving local
        # search needs half the evaluations but lost 2-3 % of S_w / strict coverage).
        best = min(feasible, key=lambda t: t.J)
        seen = {round(t.theta % math.pi, 10) for t in tried}
        step = math.radians(cfg.theta_step_deg)
        fine = math.radians(cfg.theta_refine_deg)
        for d in sorted(np.arange(-step + fine, step - 1e-9, fine), key=lambda d: (abs(d), d)):  # nearest first (as above)
            t = round((best.theta + d) % math.pi, 10)
            if t not in seen:
                seen.add(t)
                leaders.add(evaluate_theta(ctx, t, left=state.left, bound=leaders.bound))
    if not feasible and state.left is LeftCells.COLLIDING:
        # No θ lays lanes in every cell: some cell's stands all collide or stand on
        # cells dug before it (one orientation only - the θ = φ ablation - or a street
        # network). Rather than fail the site, such cells are left to their neighbours
        # and the gap stands, with a warning; sites that plan without it are unchanged.
        state.left = LeftCells.COLLIDING_OR_DUG
        retry = _Leaders(ctx, cfg.verify_max_thetas)
        for t in tried:
            retry.add(evaluate_theta(ctx, t.theta, left=state.left))
        feasible = retry.feasible
    if not feasible:
        raise _infeasible(ctx, sorted(tried, key=lambda t: t.theta))
    ranked = sorted(feasible, key=lambda t: (t.J, t.theta))
    top = tuple(t.theta for t in ranked[:3])
    for tp in _in_order(ctx, ranked, [t for t in tried if t.pruned], state, cfg.verify_max_thetas):
        ok = verify_dig_order(ctx, tp, cfg.verify_max_rounds, state)
        if ok is not None:
            return replace(ok, ranked_thetas=top)
    # Last resort: closing stands that dig the ground under the offending lane ends
    # after them - on the repaired plan with the fewest offending stands, then on the
    # best θ's plan as the DP made it.
    tries = ([state.fewest_on_dug[1]] if state.fewest_on_dug is not None else []) + [evaluate_theta(ctx, ranked[0].theta, left=state.left)]
    fallback = None
    for tp in tries:
        pats, n_bad, extra = add_closing_stands(ctx, tp.patterns)
        dp = replace(tp.dp, patterns=pats, transitions_m=tp.dp.transitions_m + extra, transition_turns=tp.dp.transition_turns + len(pats) - len(tp.patterns))
        closed = rescored(ctx, tp, dp, ranked_thetas=top)
        if n_bad == 0:
            return closed
        if fallback is None or n_bad < fallback[0]:
            fallback = (n_bad, closed)
    n_bad, best = fallback
    msg = f"area {ctx.area_id}: {n_bad} base pose(s) may stand on ground an earlier pose can dig; the local planner must leave that ground to later poses"
    return replace(best, warnings=(*best.warnings, msg))


def _in_order(ctx: AreaContext, ranked: list[ThetaPlan], pruned: list[ThetaPlan], state: SearchState, n: int) -> Iterator[ThetaPlan]:
    """The first ``n`` θ plans by (J, θ) - what the exhaustive search ranks - lazily:
    an orientation cut short by the bound is planned in full only once the plans
    ahead of it (those of lower J) have all been tried."""
    ranked = list(ranked)
    waiting = sorted(pruned, key=lambda t: (t.j_lower, t.theta))
    for _ in range(n):
        while waiting and (not ranked or waiting[0].j_lower <= ranked[0].J):
            tp = evaluate_theta(ctx, waiting.pop(0).theta, left=state.left)
            if tp.feasible:
                ranked = sorted([*ranked, tp], key=lambda t: (t.J, t.theta))
        if not ranked:
            return
        yield ranked.pop(0)


class _Leaders:
    """The θ plans of a search, in the order evaluated; only the ``keep`` best feasible
    ones by (J, θ) - those the dig-order repair may try - keep their candidate patterns
    and lane caches. A plan pushed out loses them at once (it is never repaired, and
    the K-th best J only falls), so the search holds ``keep`` plans' patterns, not
    every θ's; its J, DP solution and failure stay for the ranking and the messages."""

    def __init__(self, ctx: AreaContext, keep: int, rank: int = 0) -> None:
        self.ctx, self.keep, self.rank = ctx, keep, rank
        self.tried: list[ThetaPlan] = []
        self.feasible: list[ThetaPlan] = []

    @property
    def bound(self) -> float:
        """J of the ``rank``-th best feasible plan so far: an orientation whose J is
        bound to exceed it cannot rank among the first ``rank`` (inf: no cut)."""
        if self.rank <= 0 or len(self.feasible) < self.rank:
            return math.inf
        return sorted(t.J for t in self.feasible)[self.rank - 1]

    def add(self, tp: ThetaPlan) -> None:
        self.tried.append(tp)
        if not tp.feasible:
            self._strip(len(self.tried) - 1)
            return
        self.feasible.append(tp)
        full = [k for k, t in enumerate(self.tried) if t.feasible and t.candidates]
        if len(full) > self.keep:
            self._strip(max(full, key=lambda k: (self.tried[k].J, self.tried[k].theta)))

    def _strip(self, k: int) -> None:
        tp = self.tried[k]
        slim = replace(tp, candidates=[], blockers_after=[])
        self.tried[k] = slim
        self.feasible[:] = [slim if t is tp else t for t in self.feasible]  # in place: the search holds these lists
        tkey = round(tp.theta, 12)
        if not any(round(t.theta, 12) == tkey and t.candidates for t in self.tried):
            for key in [key for key in self.ctx.lanes_cache if key[0] == tkey]:
                del self.ctx.lanes_cache[key]


def _infeasible(ctx: AreaContext, tried: list[ThetaPlan]) -> PlanningInfeasible:
    fails = [t.dp.failure for t in tried if t.dp.failure]
    if not fails:
        return PlanningInfeasible(ctx.area_id, None, "coverage", "no orientation gives a plan")
    counts: dict[str, int] = {}
    for c, _, _ in fails:
        counts[c] = counts.get(c, 0) + 1
    constraint = max(counts, key=lambda k: (counts[k], k == "dumping"))
    ex = next(t for t in tried if t.dp.failure and t.dp.failure[0] == constraint)
    _, cell, lane = ex.dp.failure
    what = {
        "dumping": f"the lane's last stand reaches no permanent dump area, even with the lane extended by up to {ctx.config.max_lane_extension_m:g} m",
        "collision": "every stand of the lane would touch an obstacle or non-drivable ground",
        "dug ground": "the lane's stands would have to stand on ground already dug",
    }.get(constraint, constraint)
    msg = f"{what} (for all {len(tried)} orientations and 4 start corners; e.g. θ={math.degrees(ex.theta):.1f}°, cell {cell}, lane {lane})"
    return PlanningInfeasible(ctx.area_id, lane, constraint, msg)


__all__ = ["candidate_thetas", "optimise_orientation"]
