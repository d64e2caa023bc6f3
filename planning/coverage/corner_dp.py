"""Step 5b: dynamic programming over the cells' start corners and lane subroutines (eq. 2, Fig. 7).

For every cell (in the spanning tree's post-order) the candidates are lane patterns:
a *subroutine* - ``along`` (zig-zag, lanes along the sweep direction θ), ``across``
(zig-zag, lanes along the sweep line, θ + 90°), ``along_oneway`` (lanes along θ all
driven the same way, returning over undug ground; it keeps every lane's end on one
side, e.g. next to a dump area) - started from one of the four corners of the cell
(which lane first, which end first), optionally with the last lane flipped (driven
against the zig-zag parity, which changes where the cell is left).

A pattern costs ``c_p · (path + turns · turn_cost) + c_n · poses − c_a · covered``
(eq. 2's path length with turn cost, plus eq. 3's pose and area terms so the inner
DP optimises what the outer loop scores); infinite when a stand would collide with
an obstacle, stand where it may not drive, stand on a cell dug earlier, or a lane
cannot reach a dump area. The DP adds the transition to the next cell's entry
(straight, times ``detour_factor`` if it would cross dug ground or obstacles) and
keeps the cheapest continuation for every pattern: ``V_k(p) = cost(p) +
min_q [T(p, q) + V_{k+1}(q)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from planning.coverage.collision import Blocker, Footprints
from planning.coverage.dumping import DumpReach, DumpResult
from planning.coverage.lanes import CellLanes, LaneRun

INF = math.inf


@dataclass
class RunEval:
    """A lane run after the footprint and dumping checks: the stands it really uses."""

    run: LaneRun
    alpha: float
    u: np.ndarray  # stand positions along the lane, in driving order
    feasible: bool = True
    reason: str | None = None
    covered: float = 0.0
    dump: DumpResult | None = None

    @property
    def n(self) -> int:
        return len(self.u) if self.feasible else 0

    @property
    def u_kept(self) -> np.ndarray:
        return self.u

    @property
    def trimmed(self) -> bool:
        """End stands were pulled in (or the run was cut) because they were blocked."""
        return self.u is not self.run.u

    @property
    def extension(self) -> float:
        return self.dump.extended_m if self.dump is not None else 0.0

    def start_lane(self) -> tuple[float, float]:
        return float(self.u[0]), self.run.v

    def end_lane(self) -> tuple[float, float]:
        return float(self.u[-1] + self.run.direction * self.extension), self.run.v

    def internal_length(self) -> float:
        return abs(float(self.u[-1] - self.u[0])) + self.extension


def evaluate_runs(
    runs: list[LaneRun],
    alpha: float,
    footprints: Footprints,
    static: Blocker,
    dug: Blocker,
    dump: DumpReach | None,
    truncate: bool,
) -> list[RunEval]:
    """:func:`evaluate_run` for many runs of one lane frame: one footprint test per
    blocker for all stands, and one for all pulled-in end stands (the pull-ins were a
    third of a crop window's planning time when tested run by run)."""
    sizes = [len(r.u) for r in runs]
    hits_s = hits_d = None
    if (static or dug) and sum(sizes):
        boxes = footprints.boxes(np.concatenate([r.u for r in runs]), np.concatenate([np.full(len(r.u), r.v) for r in runs]))
        hits_s = np.split(static.hits_boxes(alpha, boxes), np.cumsum(sizes)[:-1])
        hits_d = np.split(dug.hits_boxes(alpha, boxes), np.cumsum(sizes)[:-1])
    out: list[RunEval] = []
    pending: list[tuple[RunEval, slice, list[tuple[str, float, float]]]] = []
    for k, r in enumerate(runs):
        hs = hits_s[k] if hits_s is not None else np.zeros(len(r.u), dtype=bool)
        hd = hits_d[k] if hits_d is not None else np.zeros(len(r.u), dtype=bool)
        ev, span, pulls = _blocked(r, alpha, truncate, hs, hd)
        out.append(ev)
        if span is not None:
            pending.append((ev, span, pulls))
    # All pull-in candidates of all runs at once: the free stand closest to the blocked one.
    reqs = [(ev, end, inner, outer) for ev, _, pulls in pending for end, inner, outer in pulls]
    free_at: dict[tuple[int, str], float] = {}
    if reqs:
        frac = np.linspace(0.0, 1.0, 9)[1:-1]
        cand = np.concatenate([outer + (inner - outer) * frac for _, _, inner, outer in reqs])
        vs = np.concatenate([np.full(len(frac), ev.run.v) for ev, _, _, _ in reqs])
        boxes = footprints.boxes(cand, vs)
        bad = static.hits_boxes(alpha, boxes) | dug.hits_boxes(alpha, boxes)
        for j, (ev, end, _, _) in enumerate(reqs):
            seg = slice(j * len(frac), (j + 1) * len(frac))
            free = np.flatnonzero(~bad[seg])
            if len(free):
                free_at[(id(ev), end)] = float(cand[seg][free[0]])
    for ev, span, _ in pending:
        u = list(ev.run.u[span])
        if (id(ev), "last") in free_at:
            u.append(free_at[(id(ev), "last")])
        if (id(ev), "first") in free_at:
            u.insert(0, free_at[(id(ev), "first")])
        ev.u = np.asarray(u)
    for ev in out:
        if ev.feasible:
            _finish(ev, footprints, static, dug, dump)
    return out


def evaluate_run(run: LaneRun, *args, **kwargs) -> RunEval:  # noqa: ANN002, ANN003 - evaluate_runs' arguments
    """Pull in blocked end stands, reject lanes blocked in the middle, then check dumping
    (:func:`evaluate_runs` for one run)."""
    return evaluate_runs([run], *args, **kwargs)[0]


def _blocked(
    run: LaneRun, alpha: float, truncate: bool, hit_static: np.ndarray, hit_dug: np.ndarray
) -> tuple[RunEval, slice | None, list[tuple[str, float, float]]]:
    """The run after its footprint tests: infeasible when blocked mid-lane, else the
    span of free stands kept and the blocked ends to pull in (end, inner, outer)."""
    ev = RunEval(run=run, alpha=alpha, u=run.u)
    bad = hit_static | hit_dug
    if not bad.any():
        return ev, None, []
    good = np.flatnonzero(~bad)
    if len(good) == 0:
        ev.feasible, ev.reason = False, "collision" if hit_static.any() else "dug ground"
        return ev, None, []
    i0, i1 = int(good[0]), int(good[-1])
    span = slice(i0, i1 + 1)
    if bad[span].any():  # blocked mid-lane: the machine cannot drive through
        ev.feasible, ev.reason = False, "collision" if hit_static[span].any() else "dug ground"
        return ev, None, []
    if not truncate:
        ev.feasible, ev.reason = False, "collision" if hit_static.any() else "dug ground"
        return ev, None, []
    # A blocked end stand is replaced by the free stand nearest to it (a shorter last step).
    pulls = []
    if i1 < len(run.u) - 1:
        pulls.append(("last", float(run.u[i1]), float(run.u[i1 + 1])))
    if i0 > 0:
        pulls.append(("first", float(run.u[i0]), float(run.u[i0 - 1])))
    return ev, span, pulls


def _finish(ev: RunEval, footprints: Footprints, static: Blocker, dug: Blocker, dump: DumpReach | None) -> None:
    """Covered area and the dumping check of a feasible run."""
    run = ev.run
    ev.covered = run.covered(float(ev.u[0]), float(ev.u[-1]))
    if dump is not None and dump.active:
        ev.dump = dump.check(ev.alpha, ev.u, run.v, run.yaw, run.direction, footprints, [static, dug], ev.covered)
        if not ev.dump.feasible:
            ev.feasible, ev.reason = False, "dumping"


@dataclass
class Pattern:
    """One way to cover a cell: ordered lane runs."""

    cell: int  # cell index (in the decomposition)
    subroutine: str
    alpha: float
    runs: list[RunEval]
    flipped: bool
    feasible: bool = True
    reason: tuple[str, int] | None = None  # (constraint, lane index in the cell)
    path_m: float = 0.0
    turns: int = 0
    n_poses: int = 0
    covered_m2: float = 0.0
    overflow_m3: float = 0.0  # soil of its lanes beyond their last stands' dump room
    entry: tuple[float, float] = (0.0, 0.0)
    exit: tuple[float, float] = (0.0, 0.0)
    corner: int = -1
    cost: float = INF


@dataclass
class Weights:
    c_p: float
    c_n: float
    c_a: float
    turn_cost_m: float
    step: float  # pose spacing
    detour_factor: float = 1.0 + math.pi / 2
    c_s: float = 0.0  # per m³ of a lane's soil beyond the dump room of its last stand


def _lane_world(pt: tuple[float, float], alpha: float) -> tuple[float, float]:
    c, s = math.cos(alpha), math.sin(alpha)
    return c * pt[0] - s * pt[1], s * pt[0] + c * pt[1]


def build_patterns(
    cell: int,
    subroutine: str,
    lanes: CellLanes,
    evals: list[tuple[RunEval, RunEval]],
    corners: list[tuple[float, float]],
    w: Weights,
    flip_last: bool,
) -> list[Pattern]:
    """All start-corner / flip variants of one subroutine for one cell."""
    n = lanes.n_lanes
    oneway = subroutine.endswith("_oneway")
    ca, sa = math.cos(lanes.alpha), math.sin(lanes.alpha)
    cu = np.array([ca * x + sa * y for x, y in corners])  # corners in the lane frame
    cv = np.array([-sa * x + ca * y for x, y in corners])
    out: list[Pattern] = []
    for asc in (True, False):
        order = list(range(n)) if asc else list(range(n - 1, -1, -1))
        for d0 in (+1, -1):
            dirs = [d0 if oneway else d0 * (1 if i % 2 == 0 else -1) for i in range(n)]
            # The start corner: the cell corner at the entry end (−u side if the first lane
            # is driven towards +u) on the first lane's side (−v side if lanes go up).
            corner = int(np.argmax(-d0 * cu + (-1 if asc else 1) * cv)) if len(corners) else -1
            variants = [False] + ([True] if flip_last and n >= 2 else [])
            for flip in variants:
                ds = list(dirs)
                if flip:
                    ds[-1] = -ds[-1]
                runs = [evals[k][0] if d > 0 else evals[k][1] for k, d in zip(order, ds)]
                out.append(_assemble(cell, subroutine, lanes.alpha, runs, flip, corner, w))
    return out


def _assemble(cell, subroutine, alpha, runs: list[RunEval], flipped, corner: int, w: Weights) -> Pattern:
    p = Pattern(cell=cell, subroutine=subroutine, alpha=alpha, runs=runs, flipped=flipped, corner=corner)
    for r in runs:
        if not r.feasible:
            p.feasible = False
            p.reason = (r.reason or "collision", r.run.lane)
            return p
    path = 0.0
    turns = 0
    for i, r in enumerate(runs):
        path += r.internal_length()
        if i + 1 < len(runs):
            a, b = r.end_lane(), runs[i + 1].start_lane()
            path += math.hypot(b[0] - a[0], b[1] - a[1])
            if runs[i + 1].run.direction != r.run.direction:
                turns += 1
    p.path_m = path
    p.turns = turns
    p.n_poses = sum(r.n for r in runs)
    p.covered_m2 = sum(r.covered for r in runs)
    p.overflow_m3 = sum(r.dump.overflow_m3 for r in runs if r.dump is not None)
    p.entry = _lane_world(runs[0].start_lane(), alpha)
    p.exit = _lane_world(runs[-1].end_lane(), alpha)
    p.cost = w.c_p * (path + turns * w.turn_cost_m) + w.c_n * p.n_poses - w.c_a * p.covered_m2 + w.c_s * p.overflow_m3
    return p


def with_runs(p: Pattern, runs: list[RunEval], w: Weights) -> Pattern:
    """``p`` with other runs (stands dropped by the final audit): path, cost, entry
    and exit recomputed."""
    return _assemble(p.cell, p.subroutine, p.alpha, runs, p.flipped, p.corner, w)


@dataclass
class DPResult:
    patterns: list[Pattern]  # chosen pattern per cell, in visiting order
    cost: float
    transitions_m: float
    transition_turns: int
    feasible_start_corners: list[int] = field(default_factory=list)
    failure: tuple[str, int, int] | None = None  # (constraint, cell, lane) when infeasible


def corner_dp(candidates: list[list[Pattern]], blockers_after: list[list[Blocker]], w: Weights) -> DPResult:
    """Backward DP over the cells in visiting order.

    ``candidates[k]`` are the patterns of the k-th visited cell; ``blockers_after[k]``
    is what the transition from cell k to k+1 must not cross (cells dug so far,
    obstacles).
    """
    m = len(candidates)
    for k, cand in enumerate(candidates):
        if not any(p.feasible for p in cand):
            reasons = [p.reason for p in cand if p.reason]
            constraint, lane = _most_common(reasons) if reasons else ("collision", 0)
            return DPResult([], INF, 0.0, 0, [], (constraint, cand[0].cell if cand else k, lane))
    # Only feasible patterns, and of those with the same entry and exit the cheapest
    # (the start corner matters for the first cell only).
    stages = [_prune(cand, keep_corner=(k == 0)) for k, cand in enumerate(candidates)]
    value = [np.array([p.cost for p in st]) for st in stages]
    nxt: list[np.ndarray] = [np.zeros(0, dtype=int)] * m
    trans: list[np.ndarray] = [np.zeros(0)] * m
    for k in range(m - 2, -1, -1):
        a, b = stages[k], stages[k + 1]
        ex_u, ex_i = np.unique(np.round(np.array([p.exit for p in a]), 6), axis=0, return_inverse=True)
        en_u, en_i = np.unique(np.round(np.array([q.entry for q in b]), 6), axis=0, return_inverse=True)
        ex_i, en_i = ex_i.reshape(-1), en_i.reshape(-1)
        d = np.hypot(ex_u[:, None, 0] - en_u[None, :, 0], ex_u[:, None, 1] - en_u[None, :, 1])
        blks = [blk for blk in blockers_after[k] if blk]
        if blks:
            segs = shapely.linestrings(np.stack([np.repeat(ex_u, len(en_u), axis=0), np.tile(en_u, (len(ex_u), 1))], axis=1))
            crossing = np.zeros(len(segs), dtype=bool)
            for blk in blks:
                crossing |= blk.hits_segments(segs)
            d = np.where(crossing.reshape(d.shape), d * w.detour_factor, d)
        dist = d[ex_i][:, en_i]
        total = w.c_p * (dist + w.turn_cost_m) + value[k + 1][None, :]
        best = np.argmin(total, axis=1)
        nxt[k] = best
        trans[k] = dist[np.arange(len(a)), best]
        value[k] = value[k] + total[np.arange(len(a)), best]
    v0 = value[0]
    if not np.isfinite(v0).any():
        return DPResult([], INF, 0.0, 0, [], ("collision", candidates[0][0].cell, 0))
    feasible_corners = sorted({stages[0][i].corner for i in np.flatnonzero(np.isfinite(v0))})
    i = int(np.argmin(v0))
    chosen = [stages[0][i]]
    tlen = 0.0
    for k in range(m - 1):
        tlen += float(trans[k][i])
        i = int(nxt[k][i])
        chosen.append(stages[k + 1][i])
    return DPResult(chosen, float(v0.min()), tlen, m - 1, feasible_corners)


def _prune(cand: list[Pattern], keep_corner: bool) -> list[Pattern]:
    best: dict[tuple, Pattern] = {}
    for p in cand:
        if not p.feasible:
            continue
        key = (round(p.entry[0], 6), round(p.entry[1], 6), round(p.exit[0], 6), round(p.exit[1], 6)) + ((p.corner,) if keep_corner else ())
        q = best.get(key)
        if q is None or p.cost < q.cost:
            best[key] = p
    return list(best.values())


def pattern_poses(patterns: list[Pattern]) -> tuple[np.ndarray, np.ndarray]:
    """Stands of a pattern sequence in order: (N × 3 array of x, y, yaw; index of the pattern of each)."""
    rows, owner = [], []
    for k, p in enumerate(patterns):
        c, s = math.cos(p.alpha), math.sin(p.alpha)
        for r in p.runs:
            yaw = (r.run.yaw + p.alpha + math.pi) % (2 * math.pi) - math.pi
            for u in r.u:
                rows.append((c * u - s * r.run.v, s * u + c * r.run.v, yaw))
                owner.append(k)
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3), np.asarray(owner, dtype=np.int64)


def _most_common(reasons: list[tuple[str, int]]) -> tuple[str, int]:
    counts: dict[str, int] = {}
    for c, _ in reasons:
        counts[c] = counts.get(c, 0) + 1
    c = max(counts, key=lambda k: (counts[k], k == "dumping"))
    lane = next(lane for cc, lane in reasons if cc == c)
    return c, lane


__all__ = ["DPResult", "Pattern", "RunEval", "Weights", "build_patterns", "corner_dp", "evaluate_run", "evaluate_runs", "pattern_poses", "with_runs"]
