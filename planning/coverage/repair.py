"""The dig-order repair of one area's θ plan against the grid check (:mod:`planning.dig_order`).

The corner DP keeps stands off whole cells visited before; the grid check also sees
ground an earlier stand reaches beyond its own cell. :func:`verify_dig_order` makes
a θ plan pass it - other patterns, shortened lane ends, a changed cell order,
closing stands - or says it cannot. What the search carries from one θ to the next
(the plan with the fewest offending stands, whether cells may be left to their
neighbours) is the explicit :class:`SearchState`, not a hidden mode of the area.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from planning.coverage.closing import close_pattern
from planning.coverage.corner_dp import Pattern, corner_dp, pattern_poses
from planning.coverage.remedies import distinct, dug_before_everywhere, least_violations, passing
from planning.coverage.theta_plan import AreaContext, LeftCells, ThetaPlan, evaluate_theta, rescored
from planning.dig_order.grid import DigOrderCheck


@dataclass
class SearchState:
    """What the θ search of one area carries across orientations.

    ``left``: the cells :func:`evaluate_theta` may leave to their neighbours (the search
    widens it once when no θ lays lanes in every cell); ``fewest_on_dug``: the θ plan
    with the fewest stands on dug ground the repair has seen (count, plan) - returned,
    with a warning, when no plan passes the grid check.
    """

    left: LeftCells = LeftCells.COLLIDING
    fewest_on_dug: tuple[int, ThetaPlan] | None = None


def verify_dig_order(ctx: AreaContext, tp: ThetaPlan, rounds: int, state: SearchState, max_reorders: int = 12) -> ThetaPlan | None:
    """A new θ plan: ``tp`` made to pass the exact dug-ground test (:class:`DigOrderCheck`), or None.

    The DP checks stands against whole cells dug before; the exact test also sees
    ground an earlier stand reaches beyond its own cell - typically into a cell
    visited later, under the end of one of its lanes (streets between buildings:
    many cells, each reaching into its neighbours). In turn:

    1. forward repair (:func:`repair_dig_order`): other patterns or shortened lane
       ends for the first offending cell, given the patterns before it;
    2. if a cell has no such pattern, it is visited just before the cell whose stands
       reach under it (that cell's stands then see it as dug and keep off it), and
       the θ plan is rebuilt in that order - up to ``max_reorders`` times;
    3. the pattern with a stand on such ground is ruled out and the DP re-run, up to
       ``rounds`` times.

    ``tp`` is not changed (nor its patterns); ``state`` is.
    """
    if not tp.feasible:
        return None
    ctx.dig_check.forget()  # the stands of the θ tried before do not come back
    seen = {tuple(tp.order)}
    best = tp
    for _ in range(max_reorders + 1):
        repaired, fail = repair_dig_order(ctx, tp, state)
        if fail is None:
            return repaired
        k, j = fail
        if j >= k:
            break
        nxt = None
        for order in _reorders(tp.order, k, j):
            if tuple(order) in seen:
                continue
            seen.add(tuple(order))
            cand = evaluate_theta(ctx, tp.theta, order, state.left)
            if cand.feasible:
                nxt = cand
                break
        if nxt is None:
            break
        tp = nxt
    tp = best
    # A cell no other pattern or order clears keeps its best pattern with closing
    # stands right after it; the cells after it are repaired knowing what those dig.
    repaired, _ = repair_dig_order(ctx, tp, state, close=True)
    if repaired is not None:
        return repaired
    for r in range(rounds + 1):
        if not tp.feasible:
            return None
        poses, owner = pattern_poses(tp.patterns)
        bad, who = ctx.dig_check.conflicts(poses)
        if not bad.any():
            return tp
        # Rule out the pattern that stands on the ground and, every other round, the one
        # that reaches it first: either change can resolve the conflict.
        blame = set(owner[bad].tolist())
        if r % 2 == 1:
            blame |= {int(owner[j]) for js in who.values() for j in js if j >= 0}
        ruled = {id(tp.patterns[k]): _ruled_out(tp.patterns[k]) for k in sorted(blame)}
        cands = [[ruled.get(id(p), p) for p in c] for c in tp.candidates]
        tp = rescored(ctx, tp, corner_dp(cands, tp.blockers_after, ctx.weights), candidates=cands)
    return None


def _ruled_out(p: Pattern) -> Pattern:
    """A copy of ``p`` the DP may not choose: it stands on dug ground."""
    return replace(p, feasible=False, cost=math.inf, reason=("dug ground", p.runs[0].run.lane if p.runs else 0))


def _reorders(order: list[int], k: int, j: int) -> list[list[int]]:
    """Visiting orders that put the cell at position ``k`` before the one at ``j`` (< k):
    ``k`` moved just before ``j``, or ``j`` moved just after ``k``."""
    a = list(order)
    a.insert(j, a.pop(k))
    b = list(order)
    b.insert(k, b.pop(j))
    return [a, b]


def repair_dig_order(
    ctx: AreaContext, tp: ThetaPlan, state: SearchState, max_backtrack: int = 64, close: bool = False
) -> tuple[ThetaPlan | None, tuple[int, int] | None]:
    """Forward repair of the DP's plan against the exact dug-ground test.

    The earliest cell with a stand on ground reached only by earlier stands keeps the
    patterns chosen before it and may only use patterns that, appended to that
    prefix, stand on no such ground (another subroutine, start corner, flipped or
    shifted lanes, lane ends shortened); the DP re-runs for that cell and the rest.
    If it has none, the patterns of the cells whose stands reach under it are varied
    (one cell at a time, up to ``max_backtrack`` patterns each): two neighbouring
    strips whose lanes both end against a wall usually need the first one's lane
    shifted away from the second. Repeats for the next offending cell. The DP's value
    of a pattern cannot include this test: which ground is reached depends on the
    patterns chosen before.

    With ``close``, a cell that still cannot be cleared keeps the pattern with the
    fewest such stands followed by closing stands (:func:`planning.coverage.closing.close_pattern`)
    that dig the ground under them after they have left; the closing stands become
    stages of the sequence of their own, so the DP and the repair of the cells after
    see what they reach.

    Returns (the repaired plan, None) when it passes, else (None, (position of the
    cell that could not be repaired, earliest position of the cells whose stands reach
    under it)). ``tp`` itself is not changed.
    """
    # One loop of ~110 lines on purpose: each remedy in turn (other patterns, varied
    # reaching cells, a changed visit order, closing stands, a dropped cell) updates
    # the prefix, the allowed patterns and the blockers together; split into
    # functions, those five lists would be threaded through every call.
    check = ctx.dig_check
    original = tp.dp
    allowed = [list(c) for c in tp.candidates]
    blockers = list(tp.blockers_after)  # grows with the closing stages
    dropped: list[int] = []  # cells left to their neighbours' stands
    full = {c[0].cell: c for c in tp.candidates if c}  # every candidate of a cell, for re-planned stages
    blocker_of = {c[0].cell: blk for c, blk in zip(tp.candidates, tp.blockers_after) if c}
    swapped: set[tuple[int, int]] = set()
    m = len(allowed)
    fail = (0, 0)
    swept = _PrefixReach(check)
    for _ in range(8 * m + 16):
        if not tp.feasible:
            break
        poses, owner = pattern_poses(tp.patterns)
        bad, who = check.stands_on_dug(poses, swept(tp.patterns, len(tp.patterns), keep=False))
        if not bad.any():
            return replace(tp, dp=replace(tp.dp, feasible_start_corners=original.feasible_start_corners)), None
        n_bad = int(bad.sum())
        if state.fewest_on_dug is None or n_bad < state.fewest_on_dug[0]:
            state.fewest_on_dug = (n_bad, tp)
        k = int(owner[int(np.argmax(bad))])
        if tp.patterns[k].subroutine == "closing":
            fail = (k, k)  # a closing stand's ground is not reached again: no remedy here
            break
        blamed = sorted({int(owner[j]) for i, js in who.items() if owner[i] == k for j in js if j >= 0} - {k})  # not PRIOR
        prefix = list(tp.patterns[:k])
        n0 = int((owner < k).sum())
        last0 = swept(tp.patterns, k)  # = check.reach(poses[:n0])
        ok = passing(ctx, tp, last0, n0, allowed[k], k, blockers, close)
        # Vary the reaching cells' patterns, latest first; a change that leaves the cell
        # with fewer offending stands is kept even if it does not clear them all (two
        # cells may reach under it).
        score = least_violations(ctx, last0, allowed[k]) if not ok else 0
        for b in reversed(blamed):
            if ok:
                break
            pre_poses, _ = pattern_poses(prefix[:b])
            nb = len(pre_poses)
            last_b = check.reach(pre_poses)
            tried = 0
            best_pb = None
            for pb in distinct(allowed[b]):
                if pb is prefix[b]:
                    continue
                if tried >= max_backtrack:
                    break
                tried += 1
                alt = prefix[:b] + [pb] + prefix[b + 1 :]
                tail, _ = pattern_poses(alt[b:])
                if check.appended_violations(last_b, tail).any():
                    continue
                last = check.reach(tail, last_b, nb)
                sc = least_violations(ctx, last, allowed[k])
                if sc < score:
                    score, best_pb = sc, pb
                    if sc == 0:
                        break
            if best_pb is not None:
                prefix = prefix[:b] + [best_pb] + prefix[b + 1 :]
                allowed[b] = [best_pb]
                pre_poses, _ = pattern_poses(prefix)
                ok = passing(ctx, tp, check.reach(pre_poses), len(pre_poses), allowed[k], k, blockers, close)
        closing: list[Pattern] = []
        moved = _visit_before(ctx, tp, allowed, blockers, prefix, k, blamed, full, blocker_of, swapped) if not ok and close else None
        if moved is not None:
            tp = moved
            continue  # the cell now comes before the one whose stands reached under it
        if not ok and close:
            pre_poses, _ = pattern_poses(prefix)
            closed = close_pattern(ctx, check.reach(pre_poses), len(pre_poses), distinct(allowed[k]))
            if closed is not None:
                ok, closing = [closed[0]], closed[1]
            elif dug_before_everywhere(ctx, check.reach(pre_poses), allowed[k]):
                # Every stand of every pattern would stand on ground the stands before
                # reach: the cell is dug from its neighbours (what they leave is for the
                # coverage stands); it gets no lanes of its own.
                dropped.append(allowed[k][0].cell)
                del allowed[k], blockers[k]
                nxt = _rerun_dp(ctx, tp, prefix, allowed[k:], blockers)
                if nxt is None:
                    break
                tp = nxt
                continue
        if not ok:
            fail = (k, blamed[0] if blamed else k)
            break
        allowed[k] = ok
        if closing:
            allowed[k + 1 : k + 1] = [[c] for c in closing]
            blockers[k + 1 : k + 1] = [blockers[k]] * len(closing)
        nxt = _rerun_dp(ctx, tp, prefix, allowed[k:], blockers)
        if nxt is None:
            break
        tp = nxt
    return None, fail


class _PrefixReach:
    """The grid check's reach after the first ``k`` patterns of a sequence, swept on from
    the kept one when that one's patterns begin the sequence (the same objects): the
    repair re-checks the whole sequence after every cell it fixes, with the patterns
    before that cell fixed, and sweeping from the first stand each time made it
    quadratic in the cells. Marking is sequential, so the arrays equal a sweep from
    the first stand. The arrays returned are read, never written, by the callers."""

    def __init__(self, check: DigOrderCheck) -> None:
        self.check = check
        self.pats: list[Pattern] = []
        self.n = 0
        self.last: np.ndarray | None = None

    def __call__(self, patterns: list[Pattern], k: int, keep: bool = True) -> np.ndarray:
        pats = patterns[:k]
        j = len(self.pats)
        if self.last is not None and j <= len(pats) and all(a is b for a, b in zip(self.pats, pats)):
            extra, _ = pattern_poses(pats[j:])
            last, n = self.check.reach(extra, self.last, self.n), self.n + len(extra)
        else:
            poses, _ = pattern_poses(pats)
            last, n = self.check.reach(poses), len(poses)
        if keep:
            self.pats, self.n, self.last = list(pats), n, last
        return last


def _rerun_dp(ctx: AreaContext, tp: ThetaPlan, prefix: list[Pattern], rest: list[list[Pattern]], blockers) -> ThetaPlan | None:
    """``tp`` with the DP over the fixed ``prefix`` and the candidates ``rest``; None if infeasible."""
    dp = corner_dp([[q] for q in prefix] + rest, blockers, ctx.weights)
    if not math.isfinite(dp.cost):
        return None
    return rescored(ctx, tp, dp)


def _visit_before(ctx: AreaContext, tp: ThetaPlan, allowed, blockers, prefix, k: int, blamed: list[int], full, blocker_of, swapped) -> ThetaPlan | None:
    """Visit the cell of stage ``k`` just before a cell whose stands reach under it
    (latest first, each pair once), if one of its patterns then passes; the stages
    after it go back to all their candidates (the repair goes on from there). Closing
    stages after it go: they were placed for the old order. Returns ``tp`` with the new
    DP solution (``allowed``/``blockers``, the repair's working lists, are updated), or None."""
    check = ctx.dig_check
    kc = allowed[k][0].cell
    for b in reversed(blamed):
        bc = prefix[b].cell
        if prefix[b].subroutine == "closing" or (kc, bc) in swapped:
            continue
        swapped.update({(kc, bc), (bc, kc)})
        pre, _ = pattern_poses(prefix[:b])
        ok = passing(ctx, tp, check.reach(pre), len(pre), full[kc], b, blockers, True)
        if not ok:
            continue
        rest = [kc] + [st[0].cell for st in allowed[b:] if st[0].subroutine != "closing" and st[0].cell != kc]
        stages = [ok] + [list(full[c]) for c in rest[1:]]
        blks = [blocker_of[c] for c in rest]
        dp = corner_dp([[q] for q in prefix[:b]] + stages, blockers[:b] + blks, ctx.weights)
        if not math.isfinite(dp.cost):
            continue
        allowed[b:] = stages
        blockers[b:] = blks
        return rescored(ctx, tp, dp)
    return None


__all__ = ["SearchState", "repair_dig_order", "verify_dig_order"]
