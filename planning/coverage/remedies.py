"""The cell-level remedies of the dig-order repair (:mod:`planning.coverage.repair`).

Given the grid check's reach of the stands before a cell (``last``), which of the
cell's candidate patterns stand on no ground only those stands reach - as they are,
or with the end stands of their lanes dropped - and how close the others come.
"""

from __future__ import annotations

import numpy as np

from planning.coverage.collision import Blocker
from planning.coverage.corner_dp import Pattern, RunEval, _assemble, pattern_poses
from planning.coverage.theta_plan import AreaContext, ThetaPlan


def dug_before_everywhere(ctx: AreaContext, last: np.ndarray, cands: list[Pattern]) -> bool:
    """Whether every stand of every feasible pattern, appended alone, stands on ground
    that the stands before (reach ``last``) reach: no lane of the cell can end anywhere."""
    check = ctx.dig_check
    feasible = [p for p in cands if p.feasible]
    if not feasible:
        return False
    poses = np.unique(np.concatenate([pattern_poses([p])[0] for p in feasible]), axis=0)
    return all(check.appended_violations(last, q[None, :])[0] for q in poses)


def least_violations(ctx: AreaContext, last: np.ndarray, cands: list[Pattern]) -> int:
    """The fewest stands on ground only earlier stands reach, over the feasible ``cands``."""
    n = [int(ctx.dig_check.appended_violations(last, pattern_poses([p])[0]).sum()) for p in cands if p.feasible]
    return min(n, default=1 << 30)


def distinct(patterns: list[Pattern]) -> list[Pattern]:
    """Feasible patterns with distinct stands, cheapest first."""
    seen: set[bytes] = set()
    out = []
    for p in sorted((p for p in patterns if p.feasible), key=lambda p: p.cost):
        key = np.round(pattern_poses([p])[0], 3).tobytes()
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def passing(
    ctx: AreaContext, tp: ThetaPlan, last: np.ndarray, n0: int, cands: list[Pattern], k: int, blockers: list | None = None, drop_lanes: bool = False
) -> list[Pattern]:
    """The patterns of ``cands`` that stand on no ground only the ``n0`` stands before
    reach (``last``: :meth:`DigOrderCheck.reach` of them), as they are or with their
    lane ends shortened."""
    check = ctx.dig_check
    ok = []
    for p in cands:
        if not p.feasible:
            continue
        if not check.appended_violations(last, pattern_poses([p])[0]).any():
            ok.append(p)
    if not ok:
        # Shorten lane ends that stand on such ground: the ground there is dug from
        # the earlier stands that reach it, so the end stand is not needed to dig it.
        before = (blockers or tp.blockers_after)[k - 1][0] if k > 0 else Blocker(None)
        for p in cands:
            if p.feasible:
                q = trim_ends(ctx, p, last, n0, before, max_drops=p.n_poses if drop_lanes else 12, drop_lanes=drop_lanes)
                if q is not None:
                    ok.append(q)
    return ok


def trim_ends(
    ctx: AreaContext, p: Pattern, last: np.ndarray, offset: int, dug_before: Blocker, max_drops: int = 12, drop_lanes: bool = False
) -> Pattern | None:
    """``p`` with the end stands of its lanes that stand on ground only earlier stands
    reach dropped (first or last stand of a lane, repeatedly), or None if a stand in
    the middle of a lane does, a lane would lose every stand or dumping fails."""
    us = [np.asarray(r.u) for r in p.runs]
    check = ctx.dig_check
    for _ in range(max_drops + 1):
        # A lane whose every stand went is left out: earlier stands reach all under it.
        kept = [(r, u) for r, u in zip(p.runs, us) if len(u)]
        if not kept:
            return None
        runs = [with_stands(ctx, r, u, dug_before) for r, u in kept]
        if any(not r.feasible for r in runs):
            return None
        q = _assemble(p.cell, p.subroutine, p.alpha, runs, p.flipped, p.corner, ctx.weights)
        bad = check.appended_violations(last, pattern_poses([q])[0])
        if not bad.any():
            return q if q is not p else None
        start = 0
        for j, u in enumerate(us):
            if not len(u):
                continue
            b = bad[start : start + len(u)]
            start += len(u)
            if not b.any():
                continue
            if len(u) < 2 and drop_lanes:
                us[j] = u[:0]
            elif len(u) < 2:
                return None
            elif b[-1]:
                us[j] = u[:-1]
            elif b[0]:
                us[j] = u[1:]
            else:
                return None
    return None


def with_stands(ctx: AreaContext, ev: RunEval, u: np.ndarray, dug_before: Blocker) -> RunEval:
    """The run ``ev`` with only the stands ``u`` (covered area and dumping recomputed)."""
    if len(u) == len(ev.u):
        return ev
    out = RunEval(run=ev.run, alpha=ev.alpha, u=u)
    out.covered = ev.run.covered(float(u[0]), float(u[-1]))
    if ctx.dump is not None and ctx.dump.active:
        out.dump = ctx.dump.check(ev.alpha, u, ev.run.v, ev.run.yaw, ev.run.direction, ctx.footprints, [ctx.static, dug_before], out.covered)
        if not out.dump.feasible:
            out.feasible, out.reason = False, "dumping"
    return out


__all__ = ["distinct", "dug_before_everywhere", "least_violations", "passing", "trim_ends", "with_stands"]
