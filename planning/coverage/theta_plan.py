"""Steps 2-5 and 7 for one area at one orientation θ: the lanes/DP stage.

Boustrophedon cells (step 2), their quotient graph (3) and minimum-branch spanning
tree (4) depend on θ only and are cached per θ; for a visiting order of the cells,
every cell's lane patterns (subroutines, start corners, flipped and shifted lanes)
are built and tested against obstacles and the cells visited before it, and the
corner DP (5, 7; eq. 2) picks one pattern per cell. The product is a
:class:`ThetaPlan`; :func:`planning.coverage.orientation.optimise_orientation`
searches θ with it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
from shapely.geometry import Polygon

from planning.config import PlannerConfig
from planning.coverage.collision import Blocker, DugCells, Footprints
from planning.coverage.corner_dp import DPResult, Pattern, RunEval, Weights, build_patterns, corner_dp, evaluate_runs
from planning.coverage.decomposition import boustrophedon_cells, cell_corners, merge_small_cells
from planning.coverage.dumping import DumpReach
from planning.coverage.lanes import CellLanes, LaneFrame, cell_lanes, lane_frame, lane_to_world
from planning.coverage.objective import CoverageObjective, angle_diff, main_axis
from planning.coverage.quotient_graph import quotient_graph
from planning.coverage.spanning_tree import branch_vertices, min_branch_spanning_tree, post_order
from planning.dig_order.grid import DigOrderCheck
from planning.workspace import DigProfile, dig_profile, lane_spacing, pose_spacing
from sitemap.machine import MachineProfile


class LeftCells(Enum):
    """Which cells without a feasible pattern :func:`evaluate_theta` leaves to their
    neighbours' stands (the value: the failure reasons that allow it)."""

    COLLIDING = ("collision",)  # every stand collides: a passage narrower than the footprint
    COLLIDING_OR_DUG = ("collision", "dug ground")  # ... or stands on cells dug before (the θ search's retry)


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
    objective: CoverageObjective | None = None  # eq. 3; None: the configuration's (CoverageObjective.of)
    profile: DigProfile = field(init=False)
    lane_spacing: float = field(init=False)
    pose_spacing: float = field(init=False)
    footprints: Footprints = field(init=False)
    phi: float = field(init=False)
    dig_check: DigOrderCheck = field(init=False)
    theta_cache: dict = field(init=False, default_factory=dict, repr=False)  # θ -> (cells, corners, tree, root)
    lanes_cache: dict = field(init=False, default_factory=dict, repr=False)  # (θ, cell, α, side) -> CellLanes

    def __post_init__(self) -> None:
        self.profile = dig_profile(self.machine)
        self.lane_spacing = lane_spacing(self.machine)
        self.pose_spacing = pose_spacing(self.machine)
        self.footprints = Footprints(self.machine, margin=True)
        cfg = self.config
        if self.objective is None:
            self.objective = CoverageObjective.of(self.machine, cfg)
        self.phi = main_axis(self.polygon)
        self.dig_check = DigOrderCheck(
            self.machine, self.polygon, cfg.coverage_sample_m, cfg.dug_check_shrink_m, cfg.dug_check_margin_m, cfg.dug_check_sure_margin_m
        )
        self.dig_check.set_prior(self.prior)

    @property
    def weights(self) -> Weights:
        """The corner DP's part of the objective."""
        return self.objective.weights


@dataclass(frozen=True)
class ThetaPlan:
    """The product of the lanes/DP stage for one orientation θ: the cells, their visiting
    order, every cell's candidate patterns and the DP's choice, and eq. 3's terms.

    Frozen: a later stage (the repair, the closing stands, the θ search) makes a new
    plan with :func:`rescored` or :func:`dataclasses.replace`, never edits this one -
    the search holds several plans at once and the repair goes back to earlier ones."""

    theta: float
    cells: list[Polygon]
    corners: list[list[tuple[float, float]]]
    order: list[int]
    branch_vertices: int
    dp: DPResult
    terms: dict[str, float] = field(default_factory=dict)
    candidates: list[list[Pattern]] = field(default_factory=list, repr=False)
    blockers_after: list[list[Blocker]] = field(default_factory=list, repr=False)
    warnings: tuple[str, ...] = ()
    ranked_thetas: tuple[float, ...] = ()  # the best feasible θ of the search, best first
    left: LeftCells = field(default_factory=lambda: LeftCells.COLLIDING)  # which cells without a pattern were left to neighbours
    j_lower: float = -math.inf  # a pruned plan's lower bound of J (the search's cut); -inf otherwise

    @property
    def pruned(self) -> bool:
        """Cut short by the θ search's bound: J ≥ ``j_lower``, not computed."""
        return math.isfinite(self.j_lower)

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


def evaluate_theta(ctx: AreaContext, theta: float, order: list[int] | None = None, left: LeftCells | None = None, bound: float = math.inf) -> ThetaPlan:
    """Steps 2-5 and 7 for one orientation (``order``: visit the cells in this order
    instead of the spanning tree's post-order - the dug-ground repair's reordering;
    ``left``: which cells without a feasible pattern are left to their neighbours).

    Stops early, with an infeasible plan, at the first cell no pattern fits (the DP
    could not pass it; the plan's failure is the one the DP would report) and, with a
    finite ``bound``, as soon as a lower bound of J exceeds it (:func:`j_lower_bound`:
    the θ search's cut of orientations that cannot rank where it looks; the plan is
    ``pruned`` and carries that bound)."""
    left = LeftCells.COLLIDING if left is None else left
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
    dug_cells = DugCells(cells)
    skipped: list[int] = []
    # Cells no pattern fits are left to their neighbours: those whose stands all
    # collide (a passage between buildings); with LeftCells.COLLIDING_OR_DUG also those
    # whose stands would stand on cells dug before them (the θ search's retry).
    leave = left.value
    rest = _CellBounds(ctx, theta, cells, order) if math.isfinite(bound) else None
    done = ctx.objective.c_ax * angle_diff(theta, ctx.phi)  # J's exact part so far: the axis term, the cells' cheapest patterns
    for c in order:
        cand = _cell_candidates(ctx, tkey, theta, cells[c], c, corners[c], dug)
        if not any(p.feasible for p in cand) and all(p.reason is None or p.reason[0] in leave for p in cand):
            # Too narrow for the footprint (a passage between buildings): no lanes of
            # its own; the neighbours' stands dig what they reach of it, the exact
            # dug-ground test keeps later stands off that ground, and the rest is
            # reported (:func:`planning.coverage.assembly.narrow_cell_warnings`). Not dug here, so not a blocker.
            skipped.append(c)
            continue
        candidates.append(cand)
        # Ground dug so far (shrunk: standing on a dug cell's edge is fine, on it is not).
        dug = dug_cells.dig(c)
        blockers_after.append([dug, ctx.static])
        if not any(p.feasible for p in cand):
            break  # the DP fails here whatever the cells after it get (its failure names this cell)
        if rest is not None:
            # The DP's cost is its patterns' costs plus transitions (≥ 0): a cell adds at
            # least its cheapest pattern, a cell not reached yet at least its bound.
            done += min(p.cost for p in cand if p.feasible)
            lower = done + rest.after(c)
            if lower > bound:
                return _pruned(ctx, theta, cells, corners, tree, order, skipped, left, lower)
    order = [c for c in order if c not in skipped]
    if candidates:
        dp = corner_dp(candidates, blockers_after, ctx.weights)
    else:  # nothing fits anywhere in the area: a true collision infeasibility
        dp = DPResult([], math.inf, 0.0, 0, [], ("collision", skipped[0] if skipped else 0, 0))
    return ThetaPlan(
        theta=theta,
        cells=cells,
        corners=corners,
        order=order,
        branch_vertices=branch_vertices(tree),
        dp=dp,
        terms=ctx.objective.terms(theta, ctx.phi, dp, ctx.polygon.area),
        candidates=candidates,
        blockers_after=blockers_after,
        left=left,
    )


def _pruned(ctx: AreaContext, theta: float, cells, corners, tree, order: list[int], skipped: list[int], left: LeftCells, lower: float) -> ThetaPlan:
    """The plan of an orientation cut short by the search's bound: infeasible, no failure, J ≥ ``lower``."""
    dp = DPResult([], math.inf, 0.0, 0, [], None)
    kept = [c for c in order if c not in skipped]
    return ThetaPlan(theta, cells, corners, kept, branch_vertices(tree), dp, terms={}, left=left, j_lower=lower)


class _CellBounds:
    """Lower bounds of what each cell adds to J at orientation θ, for the cells not
    planned yet (:func:`cell_lower_bound`), summed from a cell's position on."""

    def __init__(self, ctx: AreaContext, theta: float, cells: list[Polygon], order: list[int]) -> None:
        lb = [cell_lower_bound(ctx, theta, cells[c]) for c in order]
        tail = np.concatenate([np.cumsum(lb[::-1])[::-1], [0.0]]) if lb else np.zeros(1)
        self._after = {c: float(tail[k + 1]) for k, c in enumerate(order)}

    def after(self, c: int) -> float:
        return self._after[c]


def cell_lower_bound(ctx: AreaContext, theta: float, cell: Polygon) -> float:
    """A lower bound of the cost of any pattern the cell can get at θ (or 0: a cell
    left to its neighbours adds nothing), from its geometry alone - no footprint test.

    Per lane direction α the cell can get (θ, θ + 90°, its own axis), with n lanes
    spaced s and the sampled area R (:attr:`planning.coverage.lanes.LaneFrame.sampled_area`,
    ≥ what its runs cover, shifted or not): a run of k stands, at most ``step``
    apart and exactly ``step`` but for pulled-in end stands, covers at most
    ((k − 1)·step + W)·(s + dv) of its band (W the longest reach of the dig profile
    along the lane), so k ≥ 1 + (covered/(s + dv) − W)/step, its length is at least
    (k − 3)·step, and the pattern joins its n lanes s apart. Summed over the runs:
    ``cost ≥ c_p·(n − 1)·s − (c_a − (c_n/step + c_p)/(s + dv))·R + n·(c_n·(1 − W/step) − c_p·(W + 2·step))``
    (R → 0 if the bracket is negative; turns and transitions ≥ 0). The search's cut
    is exact as long as this holds for every pattern (the tests check it against the
    DP's patterns)."""
    cfg, w, prof = ctx.config, ctx.weights, ctx.profile
    alphas = {round(_alpha(sub, theta) % math.pi, 12) for sub in cfg.subroutines}
    if cfg.cell_axis_lanes:
        alphas.add(round(main_axis(cell) % math.pi, 12))
    reach, step = float(np.nanmax(prof.hi - prof.lo)), prof.spacing
    per_lane = min(0.0, w.c_n * (1.0 - reach / step) - w.c_p * (reach + 2.0 * step))
    best = 0.0
    for a in alphas:
        f = lane_frame(cell, a, ctx.lane_spacing, cfg.lane_sample_m)
        r, n, sp, dv = f.sampled_area, f.n, f.spacing, f.dv
        per_m2 = max(0.0, w.c_a - (w.c_n / step + w.c_p) / (sp + dv))
        best = min(best, w.c_p * (n - 1) * sp - per_m2 * r + n * per_lane)
    return best


def _cell_candidates(ctx: AreaContext, tkey: float, theta: float, cell: Polygon, c: int, corners: list[tuple[float, float]], dug: Blocker) -> list[Pattern]:
    """Every lane pattern of cell ``c`` (subroutines × lane shifts, then its own axis if
    none fits), its stands tested against the static blocker and the cells ``dug`` before."""
    cfg = ctx.config
    cache: dict[tuple[float, int], tuple[CellLanes, list[tuple[RunEval, RunEval]]] | None] = {}
    frames: dict[float, LaneFrame] = {}  # per lane direction: the cross-sections every shift of it shares
    cand: list[Pattern] = []
    subs = [(sub, _alpha(sub, theta)) for sub in cfg.subroutines]
    for sub, a in itertools.chain(subs, _own_axis(cfg, cell, theta, cand)):
        for side in (0, 1, -1, 0.5, -0.5) if cfg.shift_lanes else (0,):
            if side and not _needs_shift(cache.get((a, 0))):
                continue  # centred lanes are clean: shifting cannot do better
            if (a, side) not in cache:
                lkey = (tkey, c, round(a, 12), side)
                if lkey not in ctx.lanes_cache:
                    if a not in frames:
                        frames[a] = lane_frame(cell, a, ctx.lane_spacing, cfg.lane_sample_m)
                    ctx.lanes_cache[lkey] = cell_lanes(cell, a, ctx.profile, ctx.lane_spacing, cfg.lane_sample_m, side, frames[a])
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
            cand.extend(build_patterns(c, sub, lanes, evals, corners, ctx.weights, cfg.flip_last_lane))
    return cand


def rescored(ctx: AreaContext, tp: ThetaPlan, dp: DPResult, **changes: object) -> ThetaPlan:
    """A new plan: ``tp`` with the DP solution ``dp`` (and ``changes``), eq. 3's terms for it."""
    return replace(tp, dp=dp, terms=ctx.objective.terms(tp.theta, ctx.phi, dp, ctx.polygon.area), **changes)


@dataclass
class Stand:
    x: float
    y: float
    yaw: float
    cell: int  # index in the area's decomposition
    run: int  # index of the run within the area's plan


def stands_of(tp: ThetaPlan) -> list[list[Stand]]:
    """Poses of a θ plan, grouped per lane run, in visiting order (local frame)."""
    out: list[list[Stand]] = []
    for p in tp.patterns:
        for r in p.runs:
            x, y = lane_to_world(r.u_kept, np.full(r.n, r.run.v), p.alpha)
            yaw = (r.run.yaw + p.alpha + math.pi) % (2 * math.pi) - math.pi
            out.append([Stand(float(a), float(b), yaw, p.cell, len(out)) for a, b in zip(x, y)])
    return out


__all__ = ["AreaContext", "LeftCells", "Stand", "ThetaPlan", "cell_lower_bound", "evaluate_theta", "rescored", "stands_of"]
