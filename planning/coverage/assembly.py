"""The assembly stage: the Plan product, in the CRS's coordinates.

From the final θ plans in execution order: areas, cells (visited first, then those
too narrow for lanes), lanes and their base poses; each pose's dig patch
(:mod:`planning.dig_order`: the dig ground it is the last stand to reach, and the
site grid cells in it); the warnings of every stage (cells and areas no stand fits
in, with what stays undug) and the plan's metrics (:class:`planning.plan.PlanMetrics`).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from affine import Affine
from pyproj import CRS
from scipy.spatial import cKDTree
from shapely import affinity
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from planning.config import PlannerConfig
from planning.coverage.final_audit import FinalSequence
from planning.coverage.lanes import lane_to_world
from planning.coverage.local_site import LocalSite
from planning.coverage.objective import main_axis
from planning.coverage.theta_plan import ThetaPlan, stands_of
from planning.dig_order.exact import DugGroundAudit
from planning.dig_order.grid import DigOrderCheck
from planning.dig_order.plan import grid_cells
from planning.plan import Area, BasePose, Cell, DriveDirection, Lane, Plan, PlanMetrics
from planning.workspace import footprint_half_extents, lane_spacing, points_in_dig_zones, pose_spacing
from sitemap.machine import MachineProfile


def assemble_plan(
    site: LocalSite,
    machine: MachineProfile,
    config: PlannerConfig,
    final: FinalSequence,
    stands: list,
    order: list[int],
    crs,
    grid_transform: Affine | None,
    grid_shape: tuple[int, int] | None,
) -> Plan:  # noqa: ANN001 - crs: anything pyproj reads
    """The Plan: areas, cells, lanes and base poses in the CRS's coordinates (execution
    order), each pose's dig patch, the warnings of every stage and the metrics."""
    plans, areas, ox, oy = final.plans, site.areas, site.ox, site.oy
    stands = list(stands)
    for a in final.touched:
        stands[a] = stands_of(plans[a])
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
    plan.warnings.extend(narrow_cell_warnings(plan, ox, oy, machine, config))
    plan.warnings.extend(unplanned_area_warnings(plan, areas, [i for i, tp in enumerate(plans) if tp is None], ox, oy, machine, config))
    plan.warnings.extend(final.warnings)
    _assign_patches(plan, areas, ox, oy, machine, config)
    _metrics(plan, areas, ox, oy, machine, config, plans, order)
    plan.metrics.n_on_dug_ground = final.n_on_dug
    plan.metrics.n_gap_stands = final.n_gap
    plan.metrics.n_dropped_stands = final.n_dropped
    return plan


def _pt(p: tuple[float, float], ox: float, oy: float) -> tuple[float, float]:
    return (float(p[0] + ox), float(p[1] + oy))


def _assemble(plan: Plan, areas, plans: list[ThetaPlan], stands, order, ox, oy, machine) -> None:
    """Areas, cells, lanes and base poses of the plan in the CRS's coordinates, in execution order."""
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
            plan.cells.append(
                Cell(id=cell_id[c], area_id=aid, polygon=affinity.translate(tp.cells[c], ox, oy), corners=[_pt(q, ox, oy) for q in tp.corners[c]])
            )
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
        _add_lanes(plan, aid, tp, iter(stands[i]), cell_id, ox, oy)


def _add_lanes(plan: Plan, aid: int, tp: ThetaPlan, run_iter, cell_id: dict[int, int], ox: float, oy: float) -> None:  # noqa: ANN001 - iterator of stand runs
    """The lanes of area ``aid``'s patterns and their base poses."""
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


def _assign_patches(plan: Plan, areas, ox: float, oy: float, machine: MachineProfile, config: PlannerConfig) -> None:
    """Every base pose's dig patch (:mod:`planning.dig_order`), computed in the local
    frame over the plan's areas, and the site grid cells in it."""
    poses = np.array([[p.x - ox, p.y - oy, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    audit = DugGroundAudit(machine, unary_union(areas), tolerance=config.dug_audit_tolerance_m)
    for p, g in zip(plan.base_poses, audit.patches(poses)):
        p.dig_patch = affinity.translate(g, ox, oy) if not g.is_empty else g
        p.dig_cells = grid_cells(p.dig_patch, plan.grid_transform, plan.grid_shape) if plan.grid_shape[0] > 0 else None


def narrow_cell_warnings(plan: Plan, ox: float, oy: float, machine: MachineProfile, config: PlannerConfig) -> list[str]:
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


def unplanned_area_warnings(plan: Plan, areas, unplanned: list[int], ox, oy, machine: MachineProfile, config: PlannerConfig) -> list[str]:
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


__all__ = ["assemble_plan", "measure_coverage", "narrow_cell_warnings", "unplanned_area_warnings"]
