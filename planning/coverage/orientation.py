"""Step 6: the outer optimisation of the coverage orientation θ per area (eq. 3), and the area order.

``J(θ) = c_ax·|θ − φ| + c_p·L_p + c_n·N_w − c_a·A_c``: φ is the area's main axis (the
long side of its minimum rotated rectangle), L_p the path length (lanes, turns
charged at ``turn_cost_m``, transitions), N_w the number of base poses, A_c the
covered area. θ and θ + π give the same cells and lanes, so θ is sampled over
[0, π) every ``theta_step_deg`` (plus φ and φ + 90°, where rectilinear footprints
usually have their optimum), then refined around the best sample at
``theta_refine_deg``. Each θ runs steps 2-5 and 7; infeasible θ are skipped.

Areas are joined in the order of a small open travelling-salesman tour over their
entry/exit points (networkx's Christofides approximation on the symmetrised
exit→entry distances).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import Polygon

from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.closing import add_closing_stands, add_coverage_stands, close_pattern
from planning.coverage.collision import DUG_TOL, Blocker, Footprints
from planning.coverage.corner_dp import DPResult, Pattern, RunEval, Weights, _assemble, build_patterns, corner_dp, evaluate_runs, pattern_poses
from planning.coverage.decomposition import boustrophedon_cells, cell_corners, merge_small_cells
from planning.coverage.dumping import DumpReach
from planning.coverage.geometry import robust
from planning.coverage.lanes import CellLanes, cell_lanes
from planning.coverage.quotient_graph import quotient_graph
from planning.coverage.spanning_tree import branch_vertices, min_branch_spanning_tree, post_order
from planning.dig_order.grid import DigOrderCheck
from planning.workspace import DigProfile, dig_profile, lane_spacing, pose_spacing
from sitemap.machine import MachineProfile


def main_axis(poly: Polygon) -> float:
    """φ: direction (rad, in [0, π)) of the long side of the minimum rotated rectangle."""
    rect = poly.minimum_rotated_rectangle
    xy = np.asarray(rect.exterior.coords)
    if len(xy) < 4:
        return 0.0
    e = np.diff(xy[:3], axis=0)
    k = int(np.argmax(np.hypot(e[:, 0], e[:, 1])))
    return float(math.atan2(e[k, 1], e[k, 0]) % math.pi)


def angle_diff(a: float, b: float) -> float:
    """Distance between two undirected axes (rad, in [0, π/2])."""
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


def weights_of(machine: MachineProfile, cfg: PlannerConfig) -> Weights:
    """The corner DP's cost weights (eq. 2-3) for a machine and planner configuration."""
    turn = cfg.turn_cost_m if cfg.turn_cost_m is not None else machine.turn_cost_m
    return Weights(c_p=cfg.c_p, c_n=cfg.c_n, c_a=cfg.c_a, turn_cost_m=turn, step=pose_spacing(machine), detour_factor=cfg.detour_factor)


@dataclass
class AreaContext:
    """Everything the per-θ evaluation of one area needs (geometry in the planner's local frame)."""

    area_id: int
    polygon: Polygon
    machine: MachineProfile
    config: PlannerConfig
    static: Blocker  # obstacles ∪ no-drive (never stand there)
    dump: DumpReach | None
    prior: np.ndarray | None = None  # stands of the areas before this one (N × 3): their reach counts as dug before
    profile: DigProfile = field(init=False)
    lane_spacing: float = field(init=False)
    pose_spacing: float = field(init=False)
    footprints: Footprints = field(init=False)
    weights: Weights = field(init=False)
    phi: float = field(init=False)
    dig_check: DigOrderCheck = field(init=False)
    # The θ plan with the fewest stands on dug ground seen by the repair (count, plan):
    # what is returned, with a warning, when no plan passes the exact test.
    fewest_on_dug: tuple[int, ThetaPlan] | None = field(init=False, default=None)
    lenient: bool = field(init=False, default=False)  # leave cells to neighbours on dug-ground failures too (:func:`_search`)
    theta_cache: dict = field(init=False, default_factory=dict, repr=False)  # θ -> (cells, corners, tree, root)
    lanes_cache: dict = field(init=False, default_factory=dict, repr=False)  # (θ, cell, α, side) -> CellLanes

    def __post_init__(self) -> None:
        self.profile = dig_profile(self.machine)
        self.lane_spacing = lane_spacing(self.machine)
        self.pose_spacing = pose_spacing(self.machine)
        self.footprints = Footprints(self.machine, margin=True)
        cfg = self.config
        self.weights = weights_of(self.machine, cfg)
        self.phi = main_axis(self.polygon)
        self.dig_check = DigOrderCheck(self.machine, self.polygon, cfg.coverage_sample_m, cfg.dug_check_shrink_m, cfg.dug_check_margin_m, cfg.dug_check_sure_margin_m)
        self.dig_check.set_prior(self.prior)


@dataclass
class ThetaPlan:
    theta: float
    cells: list[Polygon]
    corners: list[list[tuple[float, float]]]
    order: list[int]
    branch_vertices: int
    dp: DPResult
    terms: dict[str, float] = field(default_factory=dict)
    candidates: list[list[Pattern]] = field(default_factory=list, repr=False)
    blockers_after: list[list[Blocker]] = field(default_factory=list, repr=False)
    warnings: list[str] = field(default_factory=list)
    ranked_thetas: list[float] = field(default_factory=list)  # the best feasible θ of the search, best first

    @property
    def feasible(self) -> bool:
        return math.isfinite(self.dp.cost)

    @property
    def J(self) -> float:
        return self.terms.get("J", math.inf)

    @property
    def patterns(self) -> list[Pattern]:
        return self.dp.patterns

    @property
    def skipped(self) -> list[int]:
        """Cells too narrow for the footprint: no lanes of their own (not in ``order``)."""
        visited = set(self.order)
        return [c for c in range(len(self.cells)) if c not in visited]


def _alpha(subroutine: str, theta: float) -> float:
    return theta if subroutine.startswith("along") else theta + math.pi / 2


def _own_axis(cfg: PlannerConfig, cell: Polygon, theta: float, cand: list[Pattern]) -> Iterator[tuple[str, float]]:
    """The cell's own main axis as a last lane direction - a generator, so it is looked
    at only after the θ and θ + 90° lanes: used when none of their patterns fits (a
    street crossing the sweep obliquely, narrower than a stand's length both ways)."""
    if not cfg.cell_axis_lanes or any(p.feasible for p in cand):
        return
    a = main_axis(cell)
    off = (a - theta) % (math.pi / 2)
    if min(off, math.pi / 2 - off) >= math.radians(10):  # else as good as the lanes tried
        yield ("axis", a)


def _needs_shift(hit) -> bool:
    """Whether sideways-shifted lanes are worth trying: always for a single lane (a shifted
    lane can be shorter: the dig zones reach further ahead off the lane's axis), for
    several lanes only if some centred run is blocked or trimmed."""
    if hit is None:
        return True
    lanes, evals = hit
    return lanes.n_lanes == 1 or any(not ev.feasible or ev.trimmed for pair in evals for ev in pair)


def evaluate_theta(ctx: AreaContext, theta: float, order: list[int] | None = None) -> ThetaPlan:
    """Steps 2-5 and 7 for one orientation (``order``: visit the cells in this order
    instead of the spanning tree's post-order - the dug-ground repair's reordering)."""
    cfg = ctx.config
    # The geometry of a θ (cells, corners, tree, lanes) does not depend on the visiting
    # order: the repair's reorderings rebuild only the order-dependent footprint tests.
    tkey = round(theta, 12)
    if tkey not in ctx.theta_cache:
        cells = merge_small_cells(boustrophedon_cells(ctx.polygon, theta), cfg.min_cell_area_m2)
        corners = [cell_corners(c, theta) for c in cells]
        g = quotient_graph(cells, corners)
        ctx.theta_cache[tkey] = (cells, corners, *min_branch_spanning_tree(g, cfg.milp_max_cells, cfg.milp_time_limit_s, cfg.milp_max_edges))
    cells, corners, tree, root = ctx.theta_cache[tkey]
    order = post_order(tree, root) if order is None else list(order)
    candidates: list[list[Pattern]] = []
    blockers_after: list[list[Blocker]] = []
    dug = Blocker(None)
    dug_union = None
    skipped: list[int] = []
    # Cells no pattern fits are left to their neighbours: those whose stands all
    # collide (a passage between buildings); in the lenient retry also those whose
    # stands would stand on cells dug before them (see :func:`_search`).
    leave = ("collision", "dug ground") if ctx.lenient else ("collision",)
    for c in order:
        cache: dict[tuple[float, int], tuple[CellLanes, list[tuple[RunEval, RunEval]]] | None] = {}
        cand: list[Pattern] = []
        subs = [(sub, _alpha(sub, theta)) for sub in cfg.subroutines]
        for sub, a in itertools.chain(subs, _own_axis(cfg, cells[c], theta, cand)):
            for side in (0, 1, -1, 0.5, -0.5) if cfg.shift_lanes else (0,):
                if side and not _needs_shift(cache.get((a, 0))):
                    continue  # centred lanes are clean: shifting cannot do better
                if (a, side) not in cache:
                    lkey = (tkey, c, round(a, 12), side)
                    if lkey not in ctx.lanes_cache:
                        ctx.lanes_cache[lkey] = cell_lanes(cells[c], a, ctx.profile, ctx.lane_spacing, cfg.lane_sample_m, side)
                    lanes = ctx.lanes_cache[lkey]
                    if lanes is None:
                        cache[(a, side)] = None
                        continue
                    flat = evaluate_runs([r for pair in lanes.runs for r in pair], a, ctx.footprints, ctx.static, dug, ctx.dump, cfg.truncate_blocked_lane_ends)
                    evals = [(flat[2 * k], flat[2 * k + 1]) for k in range(lanes.n_lanes)]
                    cache[(a, side)] = (lanes, evals)
                hit = cache[(a, side)]
                if hit is None:
                    continue
                lanes, evals = hit
                if sub.endswith("_oneway") and lanes.n_lanes == 1:
                    continue  # same as the zig-zag with one lane
                cand.extend(build_patterns(c, sub, lanes, evals, corners[c], ctx.weights, cfg.flip_last_lane))
        if not any(p.feasible for p in cand) and all(p.reason is None or p.reason[0] in leave for p in cand):
            # Too narrow for the footprint (a passage between buildings): no lanes of
            # its own; the neighbours' stands dig what they reach of it, the exact
            # dug-ground test keeps later stands off that ground, and the rest is
            # reported (:func:`narrow_cell_warnings`). Not dug here, so not a blocker.
            skipped.append(c)
            continue
        candidates.append(cand)
        # Ground dug so far (shrunk: standing on a dug cell's edge is fine, on it is not).
        dug_union = cells[c] if dug_union is None else robust(shapely.union, dug_union, cells[c])
        dug = Blocker(dug_union, shrink=DUG_TOL)
        blockers_after.append([dug, ctx.static])
    order = [c for c in order if c not in skipped]
    if candidates:
        dp = corner_dp(candidates, blockers_after, ctx.weights)
    else:  # nothing fits anywhere in the area: a true collision infeasibility
        dp = DPResult([], math.inf, 0.0, 0, [], ("collision", skipped[0] if skipped else 0, 0))
    tp = ThetaPlan(
        theta=theta, cells=cells, corners=corners, order=order, branch_vertices=branch_vertices(tree), dp=dp,
        candidates=candidates, blockers_after=blockers_after,
    )
    _score(ctx, tp)
    return tp


def _score(ctx: AreaContext, tp: ThetaPlan) -> None:
    """The terms of eq. 3 for the DP's solution."""
    tp.terms = {}
    if not tp.feasible:
        return
    w, dp = ctx.weights, tp.dp
    lanes_path = sum(p.path_m for p in dp.patterns)
    turns = sum(p.turns for p in dp.patterns) + dp.transition_turns
    path = lanes_path + dp.transitions_m
    n = sum(p.n_poses for p in dp.patterns)
    cov = sum(p.covered_m2 for p in dp.patterns)
    dax = angle_diff(tp.theta, ctx.phi)
    J = ctx.config.c_ax * dax + w.c_p * (path + turns * w.turn_cost_m) + w.c_n * n - w.c_a * cov
    tp.terms = {
        "J": J,
        "axis_deviation_rad": dax,
        "path_length_m": path,
        "turns": float(turns),
        "n_workspaces": float(n),
        "covered_area_m2": cov,
        "area_m2": ctx.polygon.area,
    }


def verify_dig_order(ctx: AreaContext, tp: ThetaPlan, rounds: int, max_reorders: int = 12) -> ThetaPlan | None:
    """The θ plan made to pass the exact dug-ground test (:class:`DigOrderCheck`), or None.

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
    """
    if not tp.feasible:
        return None
    seen = {tuple(tp.order)}
    best = tp
    for _ in range(max_reorders + 1):
        fail = repair_dig_order(ctx, tp)
        if fail is None:
            return tp
        k, j = fail
        if j >= k:
            break
        nxt = None
        for order in _reorders(tp.order, k, j):
            if tuple(order) in seen:
                continue
            seen.add(tuple(order))
            cand = evaluate_theta(ctx, tp.theta, order)
            if cand.feasible:
                nxt = cand
                break
        if nxt is None:
            break
        tp = nxt
    tp = best
    # A cell no other pattern or order clears keeps its best pattern with closing
    # stands right after it; the cells after it are repaired knowing what those dig.
    if repair_dig_order(ctx, tp, close=True) is None:
        return tp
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
        for k in sorted(blame):
            p = tp.patterns[k]
            p.feasible, p.cost = False, math.inf
            p.reason = ("dug ground", p.runs[0].run.lane if p.runs else 0)
        tp.dp = corner_dp(tp.candidates, tp.blockers_after, ctx.weights)
        _score(ctx, tp)
    return None


def _reorders(order: list[int], k: int, j: int) -> list[list[int]]:
    """Visiting orders that put the cell at position ``k`` before the one at ``j`` (< k):
    ``k`` moved just before ``j``, or ``j`` moved just after ``k``."""
    a = list(order)
    a.insert(j, a.pop(k))
    b = list(order)
    b.insert(k, b.pop(j))
    return [a, b]


def repair_dig_order(ctx: AreaContext, tp: ThetaPlan, max_backtrack: int = 64, close: bool = False) -> tuple[int, int] | None:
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

    Returns None when the plan passes, else (position of the cell that could not be
    repaired, earliest position of the cells whose stands reach under it); on failure
    ``tp`` keeps the DP's original plan.
    """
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
    for _ in range(8 * m + 16):
        if not tp.feasible:
            break
        poses, owner = pattern_poses(tp.patterns)
        bad, who = check.conflicts(poses)
        if not bad.any():
            tp.dp.feasible_start_corners = original.feasible_start_corners
            return None
        n_bad = int(bad.sum())
        if ctx.fewest_on_dug is None or n_bad < ctx.fewest_on_dug[0]:
            ctx.fewest_on_dug = (n_bad, replace(tp, dp=tp.dp, warnings=list(tp.warnings)))
        k = int(owner[int(np.argmax(bad))])
        if tp.patterns[k].subroutine == "closing":
            fail = (k, k)  # a closing stand's ground is not reached again: no remedy here
            break
        blamed = sorted({int(owner[j]) for i, js in who.items() if owner[i] == k for j in js if j >= 0} - {k})  # not PRIOR
        prefix = list(tp.patterns[:k])
        n0 = int((owner < k).sum())
        ok = _passing(ctx, tp, check.reach(poses[:n0]), n0, allowed[k], k, blockers, close)
        # Vary the reaching cells' patterns, latest first; a change that leaves the cell
        # with fewer offending stands is kept even if it does not clear them all (two
        # cells may reach under it).
        score = _least_violations(ctx, check.reach(poses[:n0]), allowed[k]) if not ok else 0
        for b in reversed(blamed):
            if ok:
                break
            pre_poses, _ = pattern_poses(prefix[:b])
            nb = len(pre_poses)
            last_b = check.reach(pre_poses)
            tried = 0
            best_pb = None
            for pb in _distinct(allowed[b]):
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
                sc = _least_violations(ctx, last, allowed[k])
                if sc < score:
                    score, best_pb = sc, pb
                    if sc == 0:
                        break
            if best_pb is not None:
                prefix = prefix[:b] + [best_pb] + prefix[b + 1 :]
                allowed[b] = [best_pb]
                pre_poses, _ = pattern_poses(prefix)
                ok = _passing(ctx, tp, check.reach(pre_poses), len(pre_poses), allowed[k], k, blockers, close)
        closing: list[Pattern] = []
        if not ok and close and _visit_before(ctx, tp, allowed, blockers, prefix, k, blamed, full, blocker_of, swapped):
            continue  # the cell now comes before the one whose stands reached under it
        if not ok and close:
            pre_poses, _ = pattern_poses(prefix)
            closed = close_pattern(ctx, check.reach(pre_poses), len(pre_poses), _distinct(allowed[k]))
            if closed is not None:
                ok, closing = [closed[0]], closed[1]
            elif _dug_before_everywhere(ctx, check.reach(pre_poses), allowed[k]):
                # Every stand of every pattern would stand on ground the stands before
                # reach: the cell is dug from its neighbours (what they leave is for the
                # coverage stands); it gets no lanes of its own.
                dropped.append(allowed[k][0].cell)
                del allowed[k], blockers[k]
                if not _rerun_dp(ctx, tp, prefix, allowed[k:], blockers):
                    break
                continue
        if not ok:
            fail = (k, blamed[0] if blamed else k)
            break
        allowed[k] = ok
        if closing:
            allowed[k + 1 : k + 1] = [[c] for c in closing]
            blockers[k + 1 : k + 1] = [blockers[k]] * len(closing)
        if not _rerun_dp(ctx, tp, prefix, allowed[k:], blockers):
            break
    tp.dp = original
    _score(ctx, tp)
    return fail


def _rerun_dp(ctx: AreaContext, tp: ThetaPlan, prefix: list[Pattern], rest: list[list[Pattern]], blockers) -> bool:
    """The DP over the fixed ``prefix`` and the candidates ``rest``; into ``tp`` if feasible."""
    dp = corner_dp([[q] for q in prefix] + rest, blockers, ctx.weights)
    if not math.isfinite(dp.cost):
        return False
    tp.dp = dp
    _score(ctx, tp)
    return True


def _visit_before(ctx: AreaContext, tp: ThetaPlan, allowed, blockers, prefix, k: int, blamed: list[int], full, blocker_of, swapped) -> bool:
    """Visit the cell of stage ``k`` just before a cell whose stands reach under it
    (latest first, each pair once), if one of its patterns then passes; the stages
    after it go back to all their candidates (the repair goes on from there). Closing
    stages after it go: they were placed for the old order. Updates ``tp.dp``."""
    check = ctx.dig_check
    kc = allowed[k][0].cell
    for b in reversed(blamed):
        bc = prefix[b].cell
        if prefix[b].subroutine == "closing" or (kc, bc) in swapped:
            continue
        swapped.update({(kc, bc), (bc, kc)})
        pre, _ = pattern_poses(prefix[:b])
        ok = _passing(ctx, tp, check.reach(pre), len(pre), full[kc], b, blockers, True)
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
        tp.dp = dp
        _score(ctx, tp)
        return True
    return False


def _dug_before_everywhere(ctx: AreaContext, last: np.ndarray, cands: list[Pattern]) -> bool:
    """Whether every stand of every feasible pattern, appended alone, stands on ground
    that the stands before (reach ``last``) reach: no lane of the cell can end anywhere."""
    check = ctx.dig_check
    feasible = [p for p in cands if p.feasible]
    if not feasible:
        return False
    poses = np.unique(np.concatenate([pattern_poses([p])[0] for p in feasible]), axis=0)
    return all(check.appended_violations(last, q[None, :])[0] for q in poses)


def _least_violations(ctx: AreaContext, last: np.ndarray, cands: list[Pattern]) -> int:
    """The fewest stands on ground only earlier stands reach, over the feasible ``cands``."""
    n = [int(ctx.dig_check.appended_violations(last, pattern_poses([p])[0]).sum()) for p in cands if p.feasible]
    return min(n, default=1 << 30)


def _distinct(patterns: list[Pattern]) -> list[Pattern]:
    """Feasible patterns with distinct stands, cheapest first."""
    seen: set[bytes] = set()
    out = []
    for p in sorted((p for p in patterns if p.feasible), key=lambda p: p.cost):
        key = np.round(pattern_poses([p])[0], 3).tobytes()
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def _passing(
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
                q = _trim_ends(ctx, p, last, n0, before, max_drops=p.n_poses if drop_lanes else 12, drop_lanes=drop_lanes)
                if q is not None:
                    ok.append(q)
    return ok


def _trim_ends(ctx: AreaContext, p: Pattern, last: np.ndarray, offset: int, dug_before: Blocker, max_drops: int = 12, drop_lanes: bool = False) -> Pattern | None:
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
        runs = [_with_stands(ctx, r, u, dug_before) for r, u in kept]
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


def _with_stands(ctx: AreaContext, ev: RunEval, u: np.ndarray, dug_before: Blocker) -> RunEval:
    """The run ``ev`` with only the stands ``u`` (covered area and dumping recomputed)."""
    if len(u) == len(ev.u):
        return ev
    out = RunEval(run=ev.run, alpha=ev.alpha, u=u)
    out.covered = ev.run.covered(float(u[0]), float(u[-1]))
    if ctx.dump is not None and ctx.dump.active:
        out.dump = ctx.dump.check(ev.alpha, u, ev.run.v, ev.run.yaw, ev.run.direction, ctx.footprints, [ctx.static, dug_before])
        if not out.dump.feasible:
            out.feasible, out.reason = False, "dumping"
    return out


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
    (:func:`planning.coverage.closing.add_coverage_stands`).
    """
    tp = _search(ctx, thetas)
    if ctx.config.coverage_stands and tp.feasible and not tp.warnings:
        pats, extra, added = add_coverage_stands(ctx, tp.patterns)
        if added:
            tp.dp = replace(tp.dp, patterns=pats, transitions_m=tp.dp.transitions_m + extra, transition_turns=tp.dp.transition_turns + added)
            _score(ctx, tp)
    if ctx.lenient:
        tp.warnings.append(
            f"area {ctx.area_id}: at no orientation do lanes fit every cell without standing on ground dug "
            "before; such cells are left to their neighbours' stands and the gap stands"
        )
    return tp


def _search(ctx: AreaContext, thetas: list[float] | None = None) -> ThetaPlan:
    cfg = ctx.config
    if thetas:
        tried = [evaluate_theta(ctx, t) for t in thetas]
        feasible = [t for t in tried if t.feasible]
        if feasible:
            ranked = sorted(feasible, key=lambda t: (t.J, t.theta))
            for tp in ranked:
                ok = verify_dig_order(ctx, tp, cfg.verify_max_rounds)
                if ok is not None:
                    return ok
        return _search(ctx)
    tried: list[ThetaPlan] = [evaluate_theta(ctx, t) for t in candidate_thetas(ctx)]
    feasible = [t for t in tried if t.feasible]
    if feasible and cfg.optimize_orientation and cfg.theta_refine_deg > 0:
        # Refine on a grid of theta_refine_deg around the best coarse θ (a halving local
        # search needs half the evaluations but lost 2-3 % of S_w / strict coverage).
        best = min(feasible, key=lambda t: t.J)
        seen = {round(t.theta % math.pi, 10) for t in tried}
        step = math.radians(cfg.theta_step_deg)
        fine = math.radians(cfg.theta_refine_deg)
        for d in np.arange(-step + fine, step - 1e-9, fine):
            t = round((best.theta + d) % math.pi, 10)
            if t not in seen:
                seen.add(t)
                tp = evaluate_theta(ctx, t)
                tried.append(tp)
                if tp.feasible:
                    feasible.append(tp)
    if not feasible and not ctx.lenient:
        # No θ lays lanes in every cell: some cell's stands all collide or stand on
        # cells dug before it (one orientation only - the θ = φ ablation - or a street
        # network). Rather than fail the site, such cells are left to their neighbours
        # and the gap stands, with a warning; sites that plan without it are unchanged.
        ctx.lenient = True
        retry = [evaluate_theta(ctx, t.theta) for t in tried]
        feasible = [t for t in retry if t.feasible]
    if not feasible:
        raise _infeasible(ctx, tried)
    ranked = sorted(feasible, key=lambda t: (t.J, t.theta))
    top = [t.theta for t in ranked[:3]]
    for tp in ranked[: cfg.verify_max_thetas]:
        ok = verify_dig_order(ctx, tp, cfg.verify_max_rounds)
        if ok is not None:
            ok.ranked_thetas = top
            return ok
    # Last resort: closing stands that dig the ground under the offending lane ends
    # after them - on the repaired plan with the fewest offending stands, then on the
    # best θ's plan as the DP made it.
    tries = ([ctx.fewest_on_dug[1]] if ctx.fewest_on_dug is not None else []) + [evaluate_theta(ctx, ranked[0].theta)]
    fallback = None
    for tp in tries:
        pats, n_bad, extra = add_closing_stands(ctx, tp.patterns)
        tp.dp = replace(tp.dp, patterns=pats, transitions_m=tp.dp.transitions_m + extra, transition_turns=tp.dp.transition_turns + len(pats) - len(tp.patterns))
        _score(ctx, tp)
        tp.ranked_thetas = top
        if n_bad == 0:
            return tp
        if fallback is None or n_bad < fallback[0]:
            fallback = (n_bad, tp)
    n_bad, best = fallback
    best.warnings.append(
        f"area {ctx.area_id}: {n_bad} base pose(s) may stand on ground an earlier pose can dig; "
        "the local planner must leave that ground to later poses"
    )
    return best


def _infeasible(ctx: AreaContext, tried: list[ThetaPlan]) -> PlanningInfeasible:
    fails = [t.dp.failure for t in tried if t.dp.failure]
    if not fails:
        return PlanningInfeasible(ctx.area_id, None, "coverage", "no orientation gives a plan")
    counts: dict[str, int] = {}
    for c, _, _ in fails:
        counts[c] = counts.get(c, 0) + 1
    constraint = max(counts, key=lambda k: (counts[k], k == "dumping"))
    ex = next((t for t in tried if t.dp.failure and t.dp.failure[0] == constraint))
    _, cell, lane = ex.dp.failure
    what = {
        "dumping": f"no pose of the lane reaches a permanent dump area, even with the lane extended by up to {ctx.config.max_lane_extension_m:g} m",
        "collision": "every stand of the lane would touch an obstacle or non-drivable ground",
        "dug ground": "the lane's stands would have to stand on ground already dug",
    }.get(constraint, constraint)
    msg = f"{what} (for all {len(tried)} orientations and 4 start corners; e.g. θ={math.degrees(ex.theta):.1f}°, cell {cell}, lane {lane})"
    return PlanningInfeasible(ctx.area_id, lane, constraint, msg)


def order_areas(entries: list[tuple[float, float]], exits: list[tuple[float, float]]) -> list[int]:
    """Visiting order of areas: an open TSP path over exit→entry distances."""
    n = len(entries)
    if n <= 2:
        if n == 2:
            d01 = math.dist(exits[0], entries[1])
            d10 = math.dist(exits[1], entries[0])
            return [0, 1] if d01 <= d10 else [1, 0]
        return list(range(n))
    g = nx.Graph()
    for i in range(n):
        for j in range(i + 1, n):
            w = 0.5 * (math.dist(exits[i], entries[j]) + math.dist(exits[j], entries[i]))
            g.add_edge(i, j, weight=w)
    path = nx.approximation.traveling_salesman_problem(g, weight="weight", cycle=False)
    seen: list[int] = []
    for v in path:
        if v not in seen:
            seen.append(v)
    return seen


__all__ = ["AreaContext", "ThetaPlan", "angle_diff", "candidate_thetas", "evaluate_theta", "main_axis", "optimise_orientation", "order_areas"]
