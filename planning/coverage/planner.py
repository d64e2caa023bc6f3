"""The global coverage planner's entry points: dig polygons or a site grid in, a Plan out.

``plan_areas`` works in a local frame (the dig area's centre subtracted, so shapely
works on small numbers), plans every connected dig area on its own (steps 2-7, see
:mod:`planning.coverage.orientation`), orders the areas as a small TSP, re-plans an
area whose stands would fall on an area dug before it, and assembles
:class:`planning.plan.Plan` in the CRS's coordinates. ``plan_site`` reads the
polygons from ``site.tif``'s bands first (:mod:`planning.coverage.areas`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import shapely
from affine import Affine
from pyproj import CRS
from scipy.spatial import cKDTree
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.areas import dig_areas, regions_from_grid
from planning.coverage.closing import closing_pattern
from planning.coverage.collision import DUG_TOL, Blocker, footprint_overlaps
from planning.coverage.corner_dp import pattern_poses, with_runs
from planning.coverage.dug_ground import closing_stand, shifted_stand
from planning.coverage.dumping import DumpReach
from planning.coverage.gap_stands import GapConfig, add_gap_stands
from planning.coverage.lanes import lane_to_world
from planning.coverage.orientation import AreaContext, ThetaPlan, main_axis, optimise_orientation, order_areas, weights_of
from planning.dig_order.exact import DugGroundAudit
from planning.dig_order.grid import DigOrderCheck
from planning.dig_order.plan import grid_cells
from planning.plan import Area, BasePose, Cell, DriveDirection, Lane, Plan, PlanMetrics
from planning.workspace import footprint_half_extents, footprint_polygon, lane_spacing, points_in_dig_zones, pose_spacing
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile


@dataclass
class _Stand:
    x: float
    y: float
    yaw: float
    cell: int  # index in the area's decomposition
    run: int  # index of the run within the area's plan


def _stands(tp: ThetaPlan) -> list[list[_Stand]]:
    """Poses of a θ plan, grouped per lane run, in visiting order (local frame)."""
    out: list[list[_Stand]] = []
    for p in tp.patterns:
        for r in p.runs:
            x, y = lane_to_world(r.u_kept, np.full(r.n, r.run.v), p.alpha)
            yaw = (r.run.yaw + p.alpha + math.pi) % (2 * math.pi) - math.pi
            out.append([_Stand(float(a), float(b), yaw, p.cell, len(out)) for a, b in zip(x, y)])
    return out


def _shift(g: BaseGeometry | None, dx: float, dy: float) -> BaseGeometry | None:
    if g is None or g.is_empty:
        return None
    return affinity.translate(g, dx, dy)


def plan_areas(
    dig: Polygon | MultiPolygon,
    machine: MachineProfile,
    config: PlannerConfig,
    obstacles: BaseGeometry | None = None,
    dump: BaseGeometry | None = None,
    no_drive: BaseGeometry | None = None,
    crs=None,
    *,
    grid_transform: Affine | None = None,
    grid_shape: tuple[int, int] | None = None,
) -> Plan:
    """Plan base poses covering ``dig``.

    ``obstacles``: no drive, no dig (the footprint with margin must not touch them);
    ``dump``: permanent dump areas (enables the dumping constraint; None = off);
    ``no_drive``: extra regions where poses must not stand. Raises
    :class:`planning.coverage.PlanningInfeasible` when an area has no feasible candidate.
    """
    t0 = time.perf_counter()
    if dig is None or dig.is_empty:
        raise PlanningInfeasible(0, None, "input", "no dig area to plan")
    bx0, by0, bx1, by1 = dig.bounds
    ox, oy = float(round((bx0 + bx1) / 2)), float(round((by0 + by1) / 2))
    dig_l = _shift(dig, -ox, -oy)
    obst_l = _shift(obstacles, -ox, -oy)
    dump_l = _shift(dump, -ox, -oy)
    nd_l = _shift(no_drive, -ox, -oy)
    areas = dig_areas(dig_l, obst_l, config.min_area_m2)
    if not areas:
        raise PlanningInfeasible(0, None, "input", f"no dig area larger than {config.min_area_m2:g} m² outside the obstacles")
    static_parts = [g for g in (obst_l, nd_l, None if config.drive_on_dump else dump_l) if g is not None]
    # No union of the parts: a surveyed site's no-drive ground is thousands of specks;
    # the Blocker takes the parts one by one (STRtree).
    static_geom = shapely.GeometryCollection(static_parts) if static_parts else None
    static = Blocker(static_geom)
    dumpr = DumpReach(machine, dump_l, config.max_lane_extension_m, pose_spacing(machine) / 4) if dump_l is not None else None

    plans: list[ThetaPlan | None] = []
    errors: list[PlanningInfeasible] = []
    for i, poly in enumerate(areas):
        try:
            plans.append(optimise_orientation(AreaContext(i, poly, machine, config, static, dumpr)))
        except PlanningInfeasible as e:
            # An area where no stand fits at all and narrower than the footprint with
            # margin is long (a gap between buildings, cut off from the rest): left to
            # the other areas' stands and reported, unless no area of the site can be
            # planned. Other constraints (dumping) and wide areas stay errors.
            hl, _ = footprint_half_extents(machine, margin=True)
            if e.constraint != "collision" or 2 * shapely.maximum_inscribed_circle(poly).length >= 2 * hl:
                raise  # a wide area whose lanes all collide is a real failure, not a gap
            errors.append(e)
            plans.append(None)
    planned = [i for i, tp in enumerate(plans) if tp is not None]
    if not planned:
        raise errors[0]
    stands: list = [_stands(tp) if tp is not None else [] for tp in plans]
    entries = [(stands[i][0][0].x, stands[i][0][0].y) for i in planned]
    exits = [(stands[i][-1][-1].x, stands[i][-1][-1].y) for i in planned]
    order = [planned[k] for k in order_areas(entries, exits)]

    # An area dug earlier is ground later areas must not stand on: re-plan those that would.
    dug_before: list[Polygon] = []
    for i in order:
        if dug_before:
            prev = unary_union(dug_before).buffer(-DUG_TOL)
            flat = [st for run in stands[i] for st in run]
            hit = footprint_overlaps(machine, np.array([s.x for s in flat]), np.array([s.y for s in flat]), np.array([s.yaw for s in flat]), prev)
            if hit.any():
                blk = Blocker(shapely.GeometryCollection([g for g in (*static_parts, unary_union(dug_before)) if g is not None]))
                best = sorted({round(plans[i].theta, 10)} | set(plans[i].ranked_thetas[:2]))
                try:
                    plans[i] = optimise_orientation(AreaContext(i, areas[i], machine, config, blk, dumpr), thetas=best)
                    stands[i] = _stands(plans[i])
                except PlanningInfeasible as e:
                    if e.constraint != "collision":
                        raise
                    # Kept as planned alone; the metrics count its stands on dug ground.
        dug_before.append(areas[i])
    _repair_cross_area(machine, config, areas, plans, stands, order, static_parts, dumpr)
    audit = DugGroundAudit(machine, dig_l, config.dug_check_shrink_m, config.dug_audit_tolerance_m)
    seq = _Sequence(machine, config, plans, order, static)
    n_gap = 0
    # Repair first, while there is room round the slivers; gap stands never put a stand
    # on dug ground, the second audit confirms it.
    _, _, n_drop0 = _audit_dug_ground(audit, seq, config.dug_audit_max_stands)
    if config.gap_stands:
        w = weights_of(machine, config)
        budget = max(200, int(config.gap_stands_per_ha * dig_l.area / 1e4))
        gap = GapConfig(sample_m=config.coverage_sample_m, min_gain_m2=w.c_n / max(w.c_a, 1e-9), max_stands=budget)
        n_gap = add_gap_stands(machine, dig_l, audit, seq.poses, seq.ends, seq.free, seq.insert, static.parts, gap)
    audit_warnings, n_on_dug, n_drop1 = _audit_dug_ground(audit, seq, config.dug_audit_max_stands)
    if n_drop0 + n_drop1:
        audit_warnings.append(
            f"{n_drop0 + n_drop1} base pose(s) dropped: they stood on ground other stands dig earlier, and no closing "
            "stand or move cleared it (the ground only they reached is left to gap stands)"
        )
    for a in seq.touched:
        stands[a] = _stands(plans[a])

    plan = Plan(
        crs=CRS.from_user_input(crs) if crs is not None else None,  # type: ignore[arg-type]
        grid_transform=grid_transform if grid_transform is not None else Affine.identity(),
        grid_shape=tuple(grid_shape) if grid_shape is not None else (0, 0),
        machine=machine,
        config=config,
    )
    _assemble(plan, areas, plans, stands, order, ox, oy, machine)
    for i in order:
        plan.warnings.extend(plans[i].warnings)
    plan.warnings.extend(_narrow_cell_warnings(plan, ox, oy, machine, config))
    plan.warnings.extend(_unplanned_area_warnings(plan, areas, [i for i, tp in enumerate(plans) if tp is None], ox, oy, machine, config))
    plan.warnings.extend(audit_warnings)
    _assign_patches(plan, areas, ox, oy, machine, config)
    _metrics(plan, areas, ox, oy, machine, config, plans, order)
    plan.metrics.n_on_dug_ground = n_on_dug
    plan.metrics.n_gap_stands = n_gap
    plan.metrics.n_dropped_stands = n_drop0 + n_drop1
    plan.metrics.plan_time_s = time.perf_counter() - t0
    return plan


def _assign_patches(plan: Plan, areas, ox: float, oy: float, machine: MachineProfile, config: PlannerConfig) -> None:
    """Every base pose's dig patch (:mod:`planning.dig_order`), computed in the local
    frame over the plan's areas, and the site grid cells in it."""
    poses = np.array([[p.x - ox, p.y - oy, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    audit = DugGroundAudit(machine, unary_union(areas), tolerance=config.dug_audit_tolerance_m)
    for p, g in zip(plan.base_poses, audit.patches(poses)):
        p.dig_patch = affinity.translate(g, ox, oy) if not g.is_empty else g
        p.dig_cells = grid_cells(p.dig_patch, plan.grid_transform, plan.grid_shape) if plan.grid_shape[0] > 0 else None


def _repair_cross_area(machine, config, areas, plans, stands, order, static_parts, dumpr) -> None:
    """Re-plan areas whose stands are on their own ground that an earlier *area's* stand
    reaches (and no later stand reaches again): close buildings' dig zones overlap.

    In execution order, each area's own exact test (:class:`DigOrderCheck`) starts from
    the reach of the stands of the areas before it (``PRIOR``); an area with such a
    stand is re-planned with that prior, so its repair (other patterns, shortened lane
    ends, closing stands) sees exactly what is dug before it, and the areas after it
    see its new stands. If the re-plan is infeasible the plan is kept (the metrics
    count the stands).
    """
    if len(order) < 2:
        return
    hl, hw = footprint_half_extents(machine, margin=False)
    reach = max((z.r_max for z in machine.zones if z.dig), default=machine.r_max) + math.hypot(hl, hw)
    done: list[list[float]] = []  # stands of the areas before, in order
    for n, a in enumerate(order):
        own = np.array([[st.x, st.y, st.yaw] for run in stands[a] for st in run], dtype=np.float64).reshape(-1, 3)
        if done:
            prior = np.asarray(done, dtype=np.float64)
            x0, y0, x1, y1 = areas[a].bounds
            near = (prior[:, 0] > x0 - reach) & (prior[:, 0] < x1 + reach) & (prior[:, 1] > y0 - reach) & (prior[:, 1] < y1 + reach)
            prior = prior[near]
            check = DigOrderCheck(machine, areas[a], config.coverage_sample_m, config.dug_check_shrink_m, config.dug_check_margin_m, config.dug_check_sure_margin_m)
            check.set_prior(prior)
            if check.base is not None and check.stands_on_dug(own, check.reach(own))[0].any():
                before = unary_union([areas[b] for b in order[:n]])
                blk = Blocker(shapely.GeometryCollection([g for g in (*static_parts, before) if g is not None and not g.is_empty]))
                best = sorted({round(plans[a].theta, 10)} | set(plans[a].ranked_thetas[:2]))
                try:
                    plans[a] = optimise_orientation(AreaContext(a, areas[a], machine, config, blk, dumpr, prior=prior), thetas=best)
                    stands[a] = _stands(plans[a])
                    own = np.array([[st.x, st.y, st.yaw] for run in stands[a] for st in run], dtype=np.float64).reshape(-1, 3)
                except PlanningInfeasible:
                    pass
        done.extend(own.tolist())


class _Sequence:
    """The stands of all areas in execution order, and inserting a one-stand pattern
    after a pattern end (closing and gap stands) or moving a stand along its lane."""

    def __init__(self, machine: MachineProfile, config: PlannerConfig, plans, order, static: Blocker) -> None:
        self.machine, self.plans, self.order, self.static = machine, plans, order, static
        self.weights = weights_of(machine, config)
        self.touched: set[int] = set()  # areas whose patterns changed
        self._build()

    def _build(self) -> None:
        rows, ends, where = [], [], []
        n0 = 0
        for a in self.order:
            poses, owner = pattern_poses(self.plans[a].patterns)
            rows.append(poses)
            for k in range(len(self.plans[a].patterns)):
                ends.append(n0 + int(np.searchsorted(owner, k, side="right")))
                where.append((a, k))
            n0 += len(poses)
        self.poses = np.concatenate(rows) if rows else np.empty((0, 3))
        self.ends = np.asarray(ends, dtype=np.int64)
        self.where = where

    def free(self, cands: list[tuple[float, float, float]]) -> np.ndarray:
        """Which stands are clear of obstacles and no-drive ground (footprint with margin)."""
        if not cands:
            return np.zeros(0, dtype=bool)
        fps = np.array([footprint_polygon(self.machine, x, y, yaw, True) for x, y, yaw in cands], dtype=object)
        return ~self.static.hits(fps) if self.static else np.ones(len(cands), dtype=bool)

    def insert(self, at: int, stand: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """A one-stand pattern after the pattern ending at index ``at`` (the first such)."""
        x, y, yaw = stand
        a, k = self.where[int(np.flatnonzero(self.ends == at)[0])]
        pats = self.plans[a].dp.patterns
        prev = pats[k].exit
        nxt = pats[k + 1].entry if k + 1 < len(pats) else None
        pats.insert(k + 1, closing_pattern(pats[k].cell, x, y, yaw, self.weights))
        extra = math.dist(prev, (x, y)) + (math.dist((x, y), nxt) - math.dist(prev, nxt) if nxt is not None else 0.0)
        self.plans[a].terms["path_length_m"] = self.plans[a].terms.get("path_length_m", 0.0) + extra
        self.touched.add(a)
        self._build()
        return self.poses, self.ends

    def shift(self, audit: DugGroundAudit, i: int, fix: int | None = None) -> bool:
        """Move stand ``i`` along its lane, by up to half the pose spacing, off the dug
        ground under it - or, with ``fix``, so that it no longer reaches the dug ground
        under stand ``fix`` (:func:`shifted_stand`); True if it moved."""
        p = int(np.searchsorted(self.ends, i, side="right"))  # the pattern holding stand i
        a, k = self.where[p]
        pat = self.plans[a].dp.patterns[k]
        j = i - (int(self.ends[p - 1]) if p > 0 else 0)
        steps = np.arange(0.1, 0.5 * pose_spacing(self.machine) + 1e-9, 0.1)
        du = np.ravel(np.column_stack([steps, -steps]))  # nearest first
        for r in pat.runs:
            if j >= len(r.u):
                j -= len(r.u)
                continue
            # The lane axis (u) in the plane; a stand keeps its lane and heading.
            c, s = math.cos(pat.alpha), math.sin(pat.alpha)
            pick = shifted_stand(audit, self.poses, i, np.column_stack([du * c, du * s]), self.free, fix)
            if pick is None:
                return False
            u = np.array(r.u, dtype=np.float64)
            u[j] += float(du[pick])
            r.u = u
            self.touched.add(a)
            self._build()
            return True
        return False

    def drop(self, audit: DugGroundAudit, i: int, max_tries: int = 30) -> tuple[int, int, bool] | None:
        """The last resort for stand ``i`` on dug ground: drop it with the fewest
        neighbours of its lane run (or its whole pattern, if the area keeps another);
        the ground only they reached is left to the gap stands. A drop that puts no
        stand on dug ground is preferred (:meth:`DugGroundAudit.removal_effect`); else
        the one that leaves the fewest stands on dug ground, if fewer than before (the
        stands it exposes are repaired in turn, so the count only falls). Returns (first
        dropped index, count, whether other stands may now be on dug ground), or None."""
        p = int(np.searchsorted(self.ends, i, side="right"))
        a, k = self.where[p]
        pats = self.plans[a].dp.patterns
        pat = pats[k]
        g0 = int(self.ends[p - 1]) if p > 0 else 0
        p0, j = g0, i - g0
        for ri, r in enumerate(pat.runs):
            if j < len(r.u):
                break
            j -= len(r.u)
            g0 += len(r.u)
        else:
            return None
        n, total = len(r.u), sum(len(q.u) for q in pat.runs)
        ranges = [(g0 + lo, g0 + lo + size) for size in range(1, n + 1) for lo in range(max(0, j - size + 1), min(j, n - size) + 1)]
        # Equal sizes: a run's ends first (the lane is shortened, not split).
        ranges.sort(key=lambda t: (t[1] - t[0], t[0] > g0 and t[1] < g0 + n))
        ranges = ranges[:max_tries]
        if len(pats) > 1 and total > n:
            ranges.append((p0, p0 + total))  # the whole pattern
        best: tuple[int, int, int, bool] | None = None  # (change, lo, hi, clean)
        for lo, hi in ranges:
            if hi - lo >= total and len(pats) == 1:
                continue  # an area keeps a pattern
            ok, change = audit.removal_effect(self.poses, list(range(lo, hi)))
            if ok:
                best = (change, lo, hi, True)
                break
            if change < 0 and (best is None or change < best[0]):
                best = (change, lo, hi, False)
        if best is None:
            return None
        _, lo, hi, clean = best
        self._remove(a, k, p0, lo, hi)
        return lo, hi - lo, not clean

    def _remove(self, a: int, k: int, p0: int, lo: int, hi: int) -> None:
        """Remove the stands ``lo:hi`` (sequence indices) of pattern ``k`` of area ``a``,
        which starts at index ``p0``; a pattern left without stands goes."""
        pats = self.plans[a].dp.patterns
        pat = pats[k]
        runs, s0 = [], p0
        for r in pat.runs:
            idx = np.arange(s0, s0 + len(r.u))
            s0 += len(r.u)
            keep = (idx < lo) | (idx >= hi)
            if keep.all():
                runs.append(r)
            elif keep.any():
                runs.append(dataclasses.replace(r, u=np.asarray(r.u)[keep], covered=r.covered * keep.sum() / len(keep)))
        prev = pats[k - 1].exit if k > 0 else None
        nxt = pats[k + 1].entry if k + 1 < len(pats) else None

        def legs(q) -> float:  # noqa: ANN001 - Pattern or None
            if q is None:
                return math.dist(prev, nxt) if prev and nxt else 0.0
            return (math.dist(prev, q.entry) if prev else 0.0) + (math.dist(q.exit, nxt) if nxt else 0.0) + q.path_m

        new = with_runs(pat, runs, self.weights) if runs else None
        terms = self.plans[a].terms
        terms["path_length_m"] = terms.get("path_length_m", 0.0) + legs(new) - legs(pat)
        if new is None:
            del pats[k]
        else:
            pats[k] = new
        self.touched.add(a)
        self._build()


def _audit_dug_ground(audit: DugGroundAudit, seq: _Sequence, max_stands: int) -> tuple[list[str], int, int]:
    """The final audit of the whole sequence (all areas, execution order) in the plane
    (:mod:`planning.coverage.dug_ground`): a stand on ground dug before it - a sliver
    the search's grid stepped over - gets a closing stand after the last stand over
    that ground, at a pattern end, or else moves along its lane, or else is dropped
    with the fewest stands of its lane run. Returns warnings, the number of stands
    left on dug ground and the number dropped."""
    pending = [r.index for r in audit.residues(seq.poses)]
    failed: list[int] = []
    budget = max_stands
    n_dropped = 0
    while pending:
        i = pending.pop(0)
        res = audit.residues(seq.poses, only=[i])
        while res and budget > 0:
            budget -= 1
            found = closing_stand(audit, seq.poses, res[0], seq.ends, seq.free)
            if found is not None:
                at, added = found
                for q, stand in enumerate(added):
                    seq.insert(at + q, stand)
                m = len(added)
                pending = [p + m if p >= at else p for p in pending]
                failed = [p + m if p >= at else p for p in failed]
                i = i + m if i >= at else i
            elif not seq.shift(audit, i) and not any(seq.shift(audit, j, fix=i) for j in res[0].reachers):
                # Neither a closing stand, nor moving it or an earlier stand reaching
                # under it: everything round it is dug (a lane end among other areas'
                # reach). Drop stands of its lane; the count on dug ground only falls.
                gone = seq.drop(audit, i)
                if gone is None:
                    break
                lo, cnt, exposed = gone
                n_dropped += cnt
                pending = [p - cnt if p >= lo + cnt else p for p in pending if not lo <= p < lo + cnt]
                failed = [p - cnt if p >= lo + cnt else p for p in failed if not lo <= p < lo + cnt]
                if exposed:  # stands the drop put on dug ground: repaired in turn
                    pending = sorted(set(pending) | ({r.index for r in audit.residues(seq.poses)} - set(failed)))
                res = []
                break
            res = audit.residues(seq.poses, only=[i])
        if res:
            failed.append(i)
    left = audit.residues(seq.poses)  # the whole sequence once more: the repairs were tested locally
    warnings = []
    if left:
        warnings.append(
            f"{len(left)} base pose(s) stand on ground an earlier pose digs and no later one reaches "
            f"(first: pose {left[0].index}); no closing stand was found for them"
        )
    return warnings, len(left), n_dropped


def _narrow_cell_warnings(plan: Plan, ox: float, oy: float, machine: MachineProfile, config: PlannerConfig) -> list[str]:
    """One warning per cell too narrow for the footprint: how much of it the stands of
    other cells reach (dig it from outside) and how much stays undug."""
    out = []
    poses = np.array([[p.x - ox, p.y - oy, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    for c in plan.cells:
        if c.visit_order >= 0:
            continue
        poly = affinity.translate(c.polygon, -ox, -oy)
        check = DigOrderCheck(machine, poly, config.coverage_sample_m)
        cell_m2 = config.coverage_sample_m**2
        unreached = float((check.reach(poses)[: check.n_grid] < 0).sum()) * cell_m2 if len(check.px) else 0.0
        across = 2 * shapely.maximum_inscribed_circle(poly).length  # the cell's widest spot
        width = 2 * footprint_half_extents(machine, margin=True)[1]
        out.append(
            f"area {c.area_id}, cell {c.id} ({poly.area:.1f} m², {across:.1f} m across at its widest; the footprint with margin "
            f"is {width:.1f} m wide): every stand of its lanes collides, so it has no lanes of its own; "
            f"{unreached:.1f} m² of it is out of every stand's reach and stays undug"
        )
    return out


def _unplanned_area_warnings(plan: Plan, areas, unplanned: list[int], ox, oy, machine: MachineProfile, config: PlannerConfig) -> list[str]:
    """Areas where no stand fits: appended to the plan's areas (no cells, no lanes), one
    warning each with the ground other areas' stands leave undug."""
    out = []
    poses = np.array([[p.x - ox, p.y - oy, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    for i in unplanned:
        aid = len(plan.areas)
        plan.areas.append(Area(id=aid, polygon=affinity.translate(areas[i], ox, oy), theta=float(main_axis(areas[i])), main_axis=float(main_axis(areas[i]))))
        check = DigOrderCheck(machine, areas[i], config.coverage_sample_m)
        unreached = float((check.reach(poses)[: check.n_grid] < 0).sum()) * config.coverage_sample_m**2 if len(check.px) else 0.0
        c = areas[i].representative_point()
        out.append(
            f"area {aid} ({areas[i].area:.1f} m² at {c.x + ox:.1f}, {c.y + oy:.1f}): no stand of the machine's footprint fits in it; "
            f"{unreached:.1f} m² of it is out of every stand's reach and stays undug"
        )
    return out


def _pt(p: tuple[float, float], ox: float, oy: float) -> tuple[float, float]:
    return (float(p[0] + ox), float(p[1] + oy))


def _assemble(plan: Plan, areas, plans: list[ThetaPlan], stands, order, ox, oy, machine) -> None:
    for aid, i in enumerate(order):
        tp = plans[i]
        cell_id = {}
        for pos, c in enumerate(tp.order):
            cid = len(plan.cells)
            cell_id[c] = cid
            plan.cells.append(
                Cell(
                    id=cid,
                    area_id=aid,
                    polygon=affinity.translate(tp.cells[c], ox, oy),
                    corners=[_pt(q, ox, oy) for q in tp.corners[c]],
                    visit_order=pos,
                )
            )
        for c in tp.skipped:  # too narrow for the footprint: no lanes, not visited
            cell_id[c] = len(plan.cells)
            plan.cells.append(Cell(id=cell_id[c], area_id=aid, polygon=affinity.translate(tp.cells[c], ox, oy), corners=[_pt(q, ox, oy) for q in tp.corners[c]]))
        first = tp.patterns[0]
        corners0 = tp.corners[first.cell]
        area = Area(
            id=aid,
            polygon=affinity.translate(areas[i], ox, oy),
            theta=float(tp.theta),
            main_axis=float(main_axis(areas[i])),
            cell_ids=[cell_id[c] for c in tp.order + tp.skipped],
            start_corner=_pt(corners0[first.corner], ox, oy),
            cost={k: float(v) for k, v in tp.terms.items()} | {"branch_vertices": float(tp.branch_vertices)},
            feasible_start_corners=[_pt(corners0[k], ox, oy) for k in tp.dp.feasible_start_corners],
        )
        plan.areas.append(area)
        run_iter = iter(stands[i])
        for p in tp.patterns:
            for j, r in enumerate(p.runs):
                run_stands = next(run_iter)
                lid = len(plan.lanes)
                sx, sy = lane_to_world(np.array([r.start_lane()[0]]), np.array([r.run.v]), p.alpha)
                ex, ey = lane_to_world(np.array([r.end_lane()[0]]), np.array([r.run.v]), p.alpha)
                dump_pt = None
                if r.dump is not None and r.dump.point is not None:
                    dx, dy = lane_to_world(np.array([r.dump.point[0]]), np.array([r.dump.point[1]]), p.alpha)
                    dump_pt = _pt((float(dx[0]), float(dy[0])), ox, oy)
                lane = Lane(
                    id=lid,
                    area_id=aid,
                    cell_id=cell_id[p.cell],
                    start=_pt((float(sx[0]), float(sy[0])), ox, oy),
                    end=_pt((float(ex[0]), float(ey[0])), ox, oy),
                    flipped=bool(p.flipped and j == len(p.runs) - 1),
                    dump_point=dump_pt,
                    extended_m=float(r.extension),
                )
                for k, st in enumerate(run_stands):
                    idx = len(plan.base_poses)
                    plan.base_poses.append(
                        BasePose(
                            index=idx,
                            x=st.x + ox,
                            y=st.y + oy,
                            yaw=st.yaw,
                            area_id=aid,
                            cell_id=cell_id[p.cell],
                            lane_id=lid,
                            drive_direction=DriveDirection.BACKWARD if k + 1 < len(run_stands) else DriveDirection.FORWARD,
                        )
                    )
                    lane.pose_ids.append(idx)
                plan.lanes.append(lane)


def measure_coverage(
    areas: list[Polygon] | BaseGeometry, machine: MachineProfile, poses: list[tuple[float, float, float]], sample: float = 0.25
) -> tuple[float, float]:
    """(strict, paper) coverage fractions on a grid of test points inside the dig areas.

    strict: the point lies in a dig zone (front, front sides) of some pose; paper: the
    point lies within R_max of some pose.
    """
    geom = unary_union(areas) if isinstance(areas, list) else areas
    x0, y0, x1, y1 = geom.bounds
    xs = np.arange(x0 + sample / 2, x1, sample)
    ys = np.arange(y0 + sample / 2, y1, sample)
    gx, gy = np.meshgrid(xs, ys)
    inside = shapely.contains_xy(geom, gx, gy)
    px, py = gx[inside], gy[inside]
    if len(px) == 0 or not poses:
        return 0.0, 0.0
    tree = cKDTree(np.column_stack([px, py]))
    strict = np.zeros(len(px), dtype=bool)
    near = np.zeros(len(px), dtype=bool)
    rmax = machine.r_max
    for x, y, yaw in poses:
        idx = np.asarray(tree.query_ball_point((x, y), rmax), dtype=np.int64)
        if len(idx) == 0:
            continue
        near[idx] = True
        todo = idx[~strict[idx]]
        if len(todo):
            strict[todo] |= points_in_dig_zones(machine, x, y, yaw, px[todo], py[todo])
    return float(strict.mean()), float(near.mean())


def _metrics(plan: Plan, areas, ox, oy, machine, config: PlannerConfig, plans: list[ThetaPlan], order) -> None:
    poses = [(p.x - ox, p.y - oy, p.yaw) for p in plan.base_poses]
    strict, paper = measure_coverage(areas, machine, poses, config.coverage_sample_m)
    inter = 0.0
    for a, b in zip(order, order[1:]):
        last = [p for p in plan.base_poses if p.area_id == order.index(a)][-1]
        first = [p for p in plan.base_poses if p.area_id == order.index(b)][0]
        inter += math.hypot(first.x - last.x, first.y - last.y)
    path = sum(plans[i].terms["path_length_m"] for i in order) + inter
    plan.metrics = PlanMetrics(
        n_areas=len(areas),
        n_cells=len(plan.cells),
        n_lanes=len(plan.lanes),
        n_workspaces=len(plan.base_poses),
        path_length_m=path,
        turns=int(sum(plans[i].terms["turns"] for i in order)),
        dig_area_m2=float(sum(a.area for a in areas)),
        covered_area_estimate_m2=float(sum(plans[i].terms["covered_area_m2"] for i in order)),
        coverage_strict=strict,
        coverage=paper,
        lane_spacing_m=lane_spacing(machine),
        pose_spacing_m=pose_spacing(machine),
        lanes_extended=int(sum(1 for ln in plan.lanes if ln.extended_m > 0)),
    )


def plan_site(site: SiteGrid, machine: MachineProfile, config: PlannerConfig) -> Plan:
    """Plan from a site grid's bands (``excavation_mask``, ``occupancy``, optional ``traversable``)."""
    # Region of interest: what any stand, its reach and its drive to a dump can touch.
    hl, hw = footprint_half_extents(machine, margin=True)
    margin = machine.r_max + math.hypot(hl, hw) + config.max_lane_extension_m + config.site_margin_m
    regions = regions_from_grid(site, config.simplify_tolerance_m, config.min_area_m2, margin=margin, bridge_gaps=config.bridge_scan_gaps_m)
    if regions.dig.is_empty:
        raise PlanningInfeasible(0, None, "input", "site has no dig area (excavation_mask code 1)")
    try:
        plan = plan_areas(
            regions.dig,
            machine,
            config,
            obstacles=regions.obstacles,
            dump=regions.dump,
            no_drive=regions.no_drive,
            crs=site.crs,
            grid_transform=site.transform,
            grid_shape=tuple(site.shape),
        )
    except PlanningInfeasible as e:
        if e.constraint != "collision" or not regions.unknown_share:
            raise
        raise PlanningInfeasible(
            e.area_id, e.lane_id, e.constraint,
            f"{e.message}; {100 * regions.unknown_share:.0f} % of the ground within reach of the dig areas has no "
            f"elevation data and is not stood on (scan gaps up to plan.bridge_scan_gaps_m = {config.bridge_scan_gaps_m:g} m "
            "are bridged): survey the site more densely",
        ) from None
    plan.warnings.extend(regions.warnings)
    if "elevation" in site and plan.base_poses:
        rows, cols = site.rowcol(np.array([p.x for p in plan.base_poses]), np.array([p.y for p in plan.base_poses]))
        elev = np.asarray(site["elevation"], dtype=np.float64)
        h, w = site.shape
        for p, r, c in zip(plan.base_poses, rows, cols):
            if 0 <= r < h and 0 <= c < w and np.isfinite(elev[r, c]):
                p.height = float(elev[r, c])
    return plan


__all__ = ["measure_coverage", "plan_areas", "plan_site"]
