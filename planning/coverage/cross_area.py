"""Between areas: re-plans of areas whose stands fall on areas dug before them.

Each area is planned on its own; once they are ordered, an area may stand on ground
an earlier area digs. :func:`replan_on_earlier_areas` re-plans an area whose stands'
footprints overlap an earlier *area* (that ground becomes a blocker);
:func:`repair_cross_area` re-plans one whose stands are on its own ground that an
earlier area's *stand* reaches (the grid check starts from that reach). Both take
the plans and return new lists; the θ plans themselves are not changed.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.ops import unary_union

from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.collision import DUG_TOL, Blocker, footprint_overlaps
from planning.coverage.local_site import LocalSite
from planning.coverage.objective import CoverageObjective
from planning.coverage.orientation import optimise_orientation
from planning.coverage.theta_plan import AreaContext, stands_of
from planning.dig_order.grid import DigOrderCheck
from planning.workspace import footprint_half_extents
from sitemap.machine import MachineProfile


def replan_on_earlier_areas(
    site: LocalSite, machine: MachineProfile, config: PlannerConfig, objective: CoverageObjective, plans: list, stands: list, order: list[int]
) -> tuple[list, list]:
    """Re-plan every area (in execution order) whose stands' footprints overlap an area
    dug before it, with that ground as a blocker, at its best orientations found before.
    An area whose re-plan is infeasible for collisions keeps its plan (the metrics count
    its stands on dug ground). Returns new (plans, stands) lists."""
    plans, stands = list(plans), list(stands)
    areas = site.areas
    pad = _pad(machine, config)
    dug_before: list[Polygon] = []
    for i in order:
        near = _near(dug_before, areas[i], pad)
        if near:
            prev = unary_union(near).buffer(-DUG_TOL)
            flat = [st for run in stands[i] for st in run]
            hit = footprint_overlaps(machine, np.array([s.x for s in flat]), np.array([s.y for s in flat]), np.array([s.yaw for s in flat]), prev)
            if hit.any():
                blk = Blocker(shapely.GeometryCollection([g for g in (*site.static_parts, unary_union(near)) if g is not None]))
                best = sorted({round(plans[i].theta, 10)} | set(plans[i].ranked_thetas[:2]))
                try:
                    plans[i] = optimise_orientation(AreaContext(i, areas[i], machine, config, blk, site.dump, objective=objective), thetas=best)
                    stands[i] = stands_of(plans[i])
                except PlanningInfeasible as e:
                    if e.constraint != "collision":
                        raise
                    # Kept as planned alone; the metrics count its stands on dug ground.
        dug_before.append(areas[i])
    return plans, stands


def _pad(machine: MachineProfile, config: PlannerConfig) -> float:
    """How far from an area's box its stands, their footprints and the paths between them reach."""
    hl, hw = footprint_half_extents(machine, margin=True)
    return machine.r_max + math.hypot(hl, hw) + config.max_lane_extension_m + 10.0


def _near(geoms: list[Polygon], area: Polygon, pad: float) -> list[Polygon]:
    """The ``geoms`` whose boxes come within ``pad`` of the area's box: only they can meet
    its stands (all of them made the union quadratic in the areas of a city window)."""
    if not geoms:
        return []
    x0, y0, x1, y1 = area.bounds
    b = shapely.bounds(np.asarray(geoms, dtype=object))
    keep = (b[:, 0] < x1 + pad) & (b[:, 2] > x0 - pad) & (b[:, 1] < y1 + pad) & (b[:, 3] > y0 - pad)
    return [g for g, k in zip(geoms, keep) if k]


def repair_cross_area(
    site: LocalSite, machine: MachineProfile, config: PlannerConfig, objective: CoverageObjective, plans: list, stands: list, order: list[int]
) -> tuple[list, list]:
    """Re-plan areas whose stands are on their own ground that an earlier *area's* stand
    reaches (and no later stand reaches again): close buildings' dig zones overlap.

    In execution order, each area's own exact test (:class:`DigOrderCheck`) starts from
    the reach of the stands of the areas before it (``PRIOR``); an area with such a
    stand is re-planned with that prior, so its repair (other patterns, shortened lane
    ends, closing stands) sees exactly what is dug before it, and the areas after it
    see its new stands. If the re-plan is infeasible the plan is kept (the metrics
    count the stands). Returns new (plans, stands) lists.
    """
    plans, stands = list(plans), list(stands)
    areas, static_parts, dumpr = site.areas, site.static_parts, site.dump
    if len(order) < 2:
        return plans, stands
    hl, hw = footprint_half_extents(machine, margin=False)
    reach = max((z.r_max for z in machine.zones if z.dig), default=machine.r_max) + math.hypot(hl, hw)
    done: list[np.ndarray] = []  # stands of the areas before, in order (one array per area)
    for n, a in enumerate(order):
        own = np.array([[st.x, st.y, st.yaw] for run in stands[a] for st in run], dtype=np.float64).reshape(-1, 3)
        if done:
            prior = np.concatenate(done)
            x0, y0, x1, y1 = areas[a].bounds
            near = (prior[:, 0] > x0 - reach) & (prior[:, 0] < x1 + reach) & (prior[:, 1] > y0 - reach) & (prior[:, 1] < y1 + reach)
            prior = prior[near]
            check = DigOrderCheck(
                machine, areas[a], config.coverage_sample_m, config.dug_check_shrink_m, config.dug_check_margin_m, config.dug_check_sure_margin_m
            )
            check.set_prior(prior)
            if check.base is not None and check.stands_on_dug(own, check.reach(own))[0].any():
                before = unary_union(_near([areas[b] for b in order[:n]], areas[a], _pad(machine, config)))
                blk = Blocker(shapely.GeometryCollection([g for g in (*static_parts, before) if g is not None and not g.is_empty]))
                best = sorted({round(plans[a].theta, 10)} | set(plans[a].ranked_thetas[:2]))
                try:
                    plans[a] = optimise_orientation(AreaContext(a, areas[a], machine, config, blk, dumpr, prior=prior, objective=objective), thetas=best)
                    stands[a] = stands_of(plans[a])
                    own = np.array([[st.x, st.y, st.yaw] for run in stands[a] for st in run], dtype=np.float64).reshape(-1, 3)
                except PlanningInfeasible:
                    pass
        done.append(own)
    return plans, stands


__all__ = ["repair_cross_area", "replan_on_earlier_areas"]
