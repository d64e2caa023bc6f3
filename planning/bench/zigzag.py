"""The plain baseline: fixed-axis zig-zag lanes along each area's main axis.

No decomposition, no orientation search, no corner choice: each connected dig area
gets its minimum rotated rectangle; lanes run along its long side, ``lane_spacing``
apart and centred across it; base poses step ``pose_spacing`` along each lane, the
machine facing the lane's start and digging while it backs towards the end, lanes
alternating in direction (boustrophedon). The layout ignores obstacles; poses whose
footprint (with the safety margin) hits an obstacle or leaves the map are dropped
and counted. Areas are visited nearest-first from the previous area's last pose.

It is what every benchmark table shows beside the full planner, so that the table
says what decomposition, search and the constraints add.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from affine import Affine
from shapely.geometry import Polygon

from planning.bench.datasets import BenchSite, iter_parts
from planning.plan import Area, BasePose, Cell, Lane, Plan, PlanMetrics
from planning.workspace import footprint_polygon, front_zone, lane_spacing, pose_spacing
from sitemap.machine import MachineProfile


@dataclass(frozen=True)
class Rect:
    """A rotated rectangle: centre, unit long axis ``u``, unit short axis ``v``, length along u, width along v."""

    cx: float
    cy: float
    u: tuple[float, float]
    v: tuple[float, float]
    length: float
    width: float

    @property
    def axis(self) -> float:
        """The main axis phi (rad, in [0, pi))."""
        return math.atan2(self.u[1], self.u[0]) % math.pi


def main_rectangle(poly: Polygon) -> Rect:
    """The minimum rotated rectangle of ``poly``, long side first (shapely's oriented envelope)."""
    # GEOS works in local coordinates here: at UTM magnitudes (1e5-1e6 m) the rotating
    # calipers lose ~1 mm.
    ox, oy = poly.centroid.x, poly.centroid.y
    env = shapely.oriented_envelope(shapely.transform(poly, lambda xy: xy - (ox, oy)))
    if env.geom_type != "Polygon":  # degenerate (a line or point): a zero-width rectangle
        env = env.buffer(1e-6, cap_style="square")
    xy = np.asarray(env.exterior.coords)[:4] + (ox, oy)
    e1, e2 = xy[1] - xy[0], xy[2] - xy[1]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    if l2 > l1:
        e1, e2, l1, l2 = e2, e1, l2, l1
    u = e1 / max(l1, 1e-12)
    u = u if (u[0] > 1e-12 or (abs(u[0]) <= 1e-12 and u[1] > 0)) else -u  # axis pointing east-ish
    v = np.array([-u[1], u[0]])
    c = xy.mean(axis=0)
    return Rect(float(c[0]), float(c[1]), (float(u[0]), float(u[1])), (float(v[0]), float(v[1])), l1, l2)


def lane_count(width: float, machine: MachineProfile) -> int:
    """Lanes needed to span ``width`` at the machine's lane spacing."""
    return max(1, math.ceil(width / lane_spacing(machine) - 1e-9))


def poses_per_lane(length: float, machine: MachineProfile) -> int:
    """Poses that dig a lane of ``length``: the front zones tile it from end to end."""
    return max(1, math.ceil(length / pose_spacing(machine) - 1e-9))


def zigzag_area(poly: Polygon, machine: MachineProfile) -> list[tuple[tuple[float, float], tuple[float, float], list[tuple[float, float, float]]]]:
    """Lanes (start, end, poses) of one area, in visiting order."""
    r = main_rectangle(poly)
    s, d = lane_spacing(machine), pose_spacing(machine)
    fz = front_zone(machine)
    n_lanes = lane_count(r.width, machine)
    m = poses_per_lane(r.length, machine)
    u, v = np.array(r.u), np.array(r.v)
    c = np.array([r.cx, r.cy])
    lanes = []
    for k in range(n_lanes):
        off = (k - (n_lanes - 1) / 2) * s
        sign = 1.0 if k % 2 == 0 else -1.0  # boustrophedon: every other lane runs back
        start = c + off * v - sign * u * r.length / 2
        end = c + off * v + sign * u * r.length / 2
        yaw = math.atan2(-sign * u[1], -sign * u[0])  # facing the lane's start
        # The first stand puts the front zone's far edge on the lane's start; each next
        # stand backs up by the zone's radial depth.
        poses = []
        for j in range(m):
            p = start + sign * u * (fz.r_max + j * d)
            poses.append((float(p[0]), float(p[1]), yaw))
        lanes.append(((float(start[0]), float(start[1])), (float(end[0]), float(end[1])), poses))
    return lanes


@dataclass
class ZigzagResult:
    plan: Plan
    n_dropped_collision: int
    n_dropped_off_map: int


def zigzag_plan(site: BenchSite, machine: MachineProfile, resolution: float = 0.5) -> ZigzagResult:
    """The zig-zag baseline's plan for a benchmark site."""
    x0, y0, x1, y1 = site.bounds()
    pad = 2 * machine.r_max
    cols = max(1, math.ceil((x1 - x0 + 2 * pad) / resolution))
    rows = max(1, math.ceil((y1 - y0 + 2 * pad) / resolution))
    plan = Plan(site.crs, Affine(resolution, 0.0, x0 - pad, 0.0, -resolution, y1 + pad), (rows, cols), machine)
    obstacles = site.obstacles if site.obstacles is not None and not site.obstacles.is_empty else None
    if obstacles is not None:
        shapely.prepare(obstacles)
    extent = site.map_extent
    if extent is not None:
        shapely.prepare(extent)
    dropped_hit = dropped_off = 0
    parts = list(iter_parts(site.dig))
    last = None
    while parts:
        # Nearest area first, from where the machine stands.
        if last is not None:
            parts.sort(key=lambda p: p.distance(shapely.Point(last)))
        poly = parts.pop(0)
        aid = len(plan.areas)
        r = main_rectangle(poly)
        area = Area(aid, poly, theta=r.axis, main_axis=r.axis, cell_ids=[aid])
        plan.areas.append(area)
        plan.cells.append(Cell(aid, aid, poly, corners=[], visit_order=aid))
        for start, end, poses in zigzag_area(poly, machine):
            lane = Lane(len(plan.lanes), aid, aid, start, end)
            for x, y, yaw in poses:
                fp = footprint_polygon(machine, x, y, yaw, margin=True)
                if obstacles is not None and obstacles.intersects(fp):
                    dropped_hit += 1
                    continue
                if extent is not None and not extent.contains(fp):
                    dropped_off += 1
                    continue
                idx = len(plan.base_poses)
                plan.base_poses.append(BasePose(idx, x, y, yaw, aid, aid, lane.id))
                lane.pose_ids.append(idx)
                last = (x, y)
            plan.lanes.append(lane)
    plan.metrics = PlanMetrics(extra={"planner": "zigzag", "n_dropped_collision": dropped_hit, "n_dropped_off_map": dropped_off})
    return ZigzagResult(plan, dropped_hit, dropped_off)
