"""The global coverage planner's entry points: dig polygons or a site grid in, a Plan out.

The paper's stages (§III-B), one module and one typed product each:

1. areas - :func:`planning.coverage.local_site.local_site` -> :class:`LocalSite`
   (the dig ground in a local frame, split into connected dig areas);
2. per area, the θ search (:func:`planning.coverage.orientation.optimise_orientation`)
   over the lanes/DP stage (:func:`planning.coverage.theta_plan.evaluate_theta`:
   decomposition, quotient graph, spanning tree, lanes, corner DP -> ThetaPlan),
   scored by the objective of eq. 3 (:class:`planning.coverage.objective.CoverageObjective`)
   and repaired against the dig-order grid check (:mod:`planning.coverage.repair`);
3. order - :func:`planning.coverage.area_order.order_areas` (a small TSP);
4. between areas - :mod:`planning.coverage.cross_area` (re-plans of areas standing
   on ground dug before them);
5. the final dig-order stage - :func:`planning.coverage.final_audit.finish_sequence`
   (the exact audit of the whole sequence, its repairs, the gap stands) -> FinalSequence;
6. assembly - :func:`planning.coverage.assembly.assemble_plan` -> :class:`planning.plan.Plan`.

``plan_site`` reads the polygons from ``site.tif``'s bands first
(:mod:`planning.coverage.areas`).
"""

from __future__ import annotations

import math
import time

import numpy as np
import shapely
from affine import Affine
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.area_order import order_areas
from planning.coverage.areas import regions_from_grid
from planning.coverage.assembly import assemble_plan, measure_coverage
from planning.coverage.cross_area import repair_cross_area, replan_on_earlier_areas
from planning.coverage.final_audit import finish_sequence
from planning.coverage.local_site import LocalSite, local_site
from planning.coverage.objective import CoverageObjective
from planning.coverage.orientation import optimise_orientation
from planning.coverage.soil_room import soil_room_warnings
from planning.coverage.theta_plan import AreaContext, ThetaPlan, stands_of
from planning.plan import Plan
from planning.workspace import footprint_half_extents
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile


def plan_areas(
    dig: Polygon | MultiPolygon,
    machine: MachineProfile,
    config: PlannerConfig,
    obstacles: BaseGeometry | None = None,
    dump: BaseGeometry | None = None,
    no_drive: BaseGeometry | None = None,
    crs=None,  # noqa: ANN001 - anything pyproj's CRS reads
    *,
    grid_transform: Affine | None = None,
    grid_shape: tuple[int, int] | None = None,
    objective: CoverageObjective | None = None,
    cut_depth_m: float | None = None,
    thetas: dict[int, list[float]] | None = None,
) -> Plan:
    """Plan base poses covering ``dig``.

    ``obstacles``: no drive, no dig (the footprint with margin must not touch them);
    ``dump``: permanent dump areas (enables the dumping constraint; None = off);
    ``no_drive``: extra regions where poses must not stand; ``objective``: eq. 3
    (None: the configuration's weights); ``cut_depth_m``: the mean design cut depth, for
    the warning on lanes whose soil exceeds the dump room of their last stand
    (:mod:`planning.coverage.soil_room`; None = no check); ``thetas``: area index -> the
    orientations to try for it (a re-plan at a next-ranked θ; the full search if none is
    feasible). Raises
    :class:`planning.coverage.PlanningInfeasible` when an area has no feasible candidate.
    """
    t0 = time.perf_counter()
    objective = objective if objective is not None else CoverageObjective.of(machine, config)
    site = local_site(dig, machine, config, obstacles, dump, no_drive, cut_depth_m)
    plans = plan_each_area(site, machine, config, objective, thetas)
    stands: list = [stands_of(tp) if tp is not None else [] for tp in plans]
    planned = [i for i, tp in enumerate(plans) if tp is not None]
    entries = [(stands[i][0][0].x, stands[i][0][0].y) for i in planned]
    exits = [(stands[i][-1][-1].x, stands[i][-1][-1].y) for i in planned]
    order = [planned[k] for k in order_areas(entries, exits)]
    plans, stands = replan_on_earlier_areas(site, machine, config, objective, plans, stands, order)
    plans, stands = repair_cross_area(site, machine, config, objective, plans, stands, order)
    final = finish_sequence(machine, config, site.dig, plans, order, site.static)
    plan = assemble_plan(site, machine, config, final, stands, order, crs, grid_transform, grid_shape)
    plan.warnings.extend(soil_room_warnings(plan, dump, cut_depth_m, config.dump_room_height_m))
    plan.theta_rankings = {i: tuple(tp.ranked_thetas) or (tp.theta,) for i, tp in enumerate(plans) if tp is not None}
    plan.metrics.plan_time_s = time.perf_counter() - t0
    return plan


def plan_each_area(
    site: LocalSite, machine: MachineProfile, config: PlannerConfig, objective: CoverageObjective, thetas: dict[int, list[float]] | None = None
) -> list[ThetaPlan | None]:
    """The θ plan of every dig area on its own (None for an area no stand fits in);
    ``thetas``: the orientations to try for some areas (else the full θ search)."""
    plans: list[ThetaPlan | None] = []
    errors: list[PlanningInfeasible] = []
    for i, poly in enumerate(site.areas):
        try:
            ctx = AreaContext(i, poly, machine, config, site.static, site.dump, objective=objective)
            plans.append(optimise_orientation(ctx, (thetas or {}).get(i)))
        except PlanningInfeasible as e:
            e.polygon = affinity.translate(poly, site.ox, site.oy)  # the area in site coordinates, for messages naming the placemark
            # An area where no stand fits at all and narrower than the footprint with
            # margin is long (a gap between buildings, cut off from the rest): left to
            # the other areas' stands and reported, unless no area of the site can be
            # planned. Other constraints (dumping) and wide areas stay errors.
            hl, _ = footprint_half_extents(machine, margin=True)
            if e.constraint != "collision" or 2 * shapely.maximum_inscribed_circle(poly).length >= 2 * hl:
                raise  # a wide area whose lanes all collide is a real failure, not a gap
            errors.append(e)
            plans.append(None)
    if all(tp is None for tp in plans):
        raise errors[0]
    return plans


def plan_site(site: SiteGrid, machine: MachineProfile, config: PlannerConfig, thetas: dict[int, list[float]] | None = None) -> Plan:
    """Plan from a site grid's bands (``excavation_mask``, ``occupancy``, optional ``traversable``);
    ``thetas`` as :func:`plan_areas`'s."""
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
            cut_depth_m=mean_cut_depth(site),
            thetas=thetas,
        )
    except PlanningInfeasible as e:
        if e.constraint != "collision" or not regions.unknown_share:
            raise
        wrapped = PlanningInfeasible(
            e.area_id,
            e.lane_id,
            e.constraint,
            f"{e.message}; {100 * regions.unknown_share:.0f} % of the ground within reach of the dig areas has no "
            f"elevation data and is not stood on (scan gaps up to plan.bridge_scan_gaps_m = {config.bridge_scan_gaps_m:g} m "
            "are bridged): survey the site more densely",
        )
        wrapped.polygon = e.polygon
        raise wrapped from None
    plan.warnings.extend(regions.warnings)
    if "elevation" in site and plan.base_poses:
        rows, cols = site.rowcol(np.array([p.x for p in plan.base_poses]), np.array([p.y for p in plan.base_poses]))
        elev = np.asarray(site["elevation"], dtype=np.float64)
        h, w = site.shape
        for p, r, c in zip(plan.base_poses, rows, cols):
            if 0 <= r < h and 0 <= c < w and np.isfinite(elev[r, c]):
                p.height = float(elev[r, c])
    return plan


def mean_cut_depth(site: SiteGrid) -> float | None:
    """Mean design cut (elevation − target, m) over the dig cells, None without the bands."""
    if "elevation" not in site or "target_elevation" not in site:
        return None
    mask = np.nan_to_num(np.asarray(site["excavation_mask"], dtype=np.float64), nan=0.0)
    with np.errstate(invalid="ignore"):
        d = np.asarray(site["elevation"], dtype=np.float64) - np.asarray(site["target_elevation"], dtype=np.float64)
    d = d[(mask == 1) & np.isfinite(d)]
    return float(np.maximum(d, 0.0).mean()) if d.size else None


__all__ = ["mean_cut_depth", "measure_coverage", "plan_areas", "plan_each_area", "plan_site"]
