"""Gap stands (planning.coverage.gap_stands): ground no lane reaches gets stands of its own.

Known truth: generated sites where the lanes of one sweep orientation cannot enter
a passage (oblique, a little wider than the footprint with margin, closed at its
end), so only stands facing along it dig it; every stand must stay collision-free
and off dug ground, judged by the brute-force definition on grids the planner never
used.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import Polygon, box
from test_coverage_dig_order import on_dug_reference

from planning.config import PlannerConfig
from planning.coverage.gap_stands import GapConfig, add_gap_stands
from planning.coverage.planner import plan_areas
from planning.dig_order.exact import DugGroundAudit
from planning.workspace import footprint_polygon, points_in_dig_zones
from sitemap.machine import MachineProfile

M = MachineProfile()


def _reached(area, poses, sample=0.2) -> float:
    """Strict coverage on a grid: the share of the area's points inside some dig zone."""
    x0, y0, x1, y1 = area.bounds
    gx, gy = np.meshgrid(np.arange(x0 + sample / 2, x1, sample), np.arange(y0 + sample / 2, y1, sample))
    inside = shapely.contains_xy(area, gx, gy)
    px, py = gx[inside], gy[inside]
    hit = np.zeros(len(px), dtype=bool)
    for x, y, yaw in poses:
        hit |= points_in_dig_zones(M, x, y, yaw, px, py)
    return float(hit.mean())


def test_gap_stands_dig_a_strip_no_stand_reaches():
    """A 30 m × 5 m strip between walls (room for the footprint with margin, not much
    more) with one stand at its west end facing away: the pass adds stands that dig
    it, none on ground dug before it, none touching the walls.

    The pass is greedy (largest gain first), not a lane planner: a stand's own
    footprint stays undug unless a later stand reaches it, so it digs about half of
    such a strip; lanes would dig nearly all of it (that is the areas' job)."""
    dig = box(0, 0, 30, 5)
    walls = box(-50, -50, 80, 60).difference(box(-1.5, -0.5, 31.5, 5.5))
    poses = [(2.0, 2.5, math.pi)]
    audit = DugGroundAudit(M, dig)

    def free(cands):
        fps = [footprint_polygon(M, x, y, yaw, True) for x, y, yaw in cands]
        return ~np.asarray(shapely.intersects(walls, fps), dtype=bool)

    def insert(at, stand):
        poses.insert(at, stand)
        arr = np.asarray(poses, dtype=np.float64)
        return arr, np.arange(1, len(poses) + 1)

    before = _reached(dig, np.asarray(poses))
    added = add_gap_stands(M, dig, audit, np.asarray(poses), np.array([1]), free, insert, shapely.get_parts(walls), GapConfig())
    arr = np.asarray(poses)
    assert before == 0.0
    assert added >= 3 and len(arr) == added + 1
    assert _reached(dig, arr) >= 0.5
    assert audit.residues(arr) == []
    assert not on_dug_reference(dig, arr, sample=0.1, shrink=0.1).any()
    assert free([tuple(p) for p in arr]).all()


def _passage_site(angle_deg: float = 30.0, width: float = 4.3, length: float = 24.0):
    """An open yard (40 m × 30 m) with a passage of ``width`` m leaving its east side at
    ``angle_deg`` through a building block and ending blind inside it."""
    yard = box(0, 0, 40, 30)
    passage = affinity.rotate(box(38, 15 - width / 2, 38 + length, 15 + width / 2), angle_deg, origin=(38, 15))
    block = box(40, -2, 70, 40)
    dig = yard.union(passage.intersection(box(38, -2, 70, 40)))
    obstacles = block.difference(passage)
    return dig, obstacles, passage.intersection(block)


def test_oblique_blind_passage_is_dug_and_never_stood_on_when_dug():
    dig, obstacles, passage = _passage_site()
    plan = plan_areas(dig, M, PlannerConfig(), obstacles=obstacles)
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])
    fps = [footprint_polygon(M, x, y, yaw, True) for x, y, yaw in poses]
    assert not np.asarray(shapely.intersects(obstacles, fps)).any()
    assert plan.metrics.n_on_dug_ground == 0
    for sample in (0.2, 0.07):
        assert not on_dug_reference(dig, poses, sample=sample, shrink=0.1).any()
    assert _reached(passage, poses) >= 0.85  # the blind end's last metres lie under the last stand
    assert _reached(dig, poses) >= 0.97


def test_gap_stands_only_add_reach():
    """Switching the pass off leaves the passage short of what it reaches with it."""
    dig, obstacles, passage = _passage_site(angle_deg=35.0)
    on = plan_areas(dig, M, PlannerConfig(), obstacles=obstacles)
    off = plan_areas(dig, M, PlannerConfig(gap_stands=False, cell_axis_lanes=False), obstacles=obstacles)
    p_on = np.array([[p.x, p.y, p.yaw] for p in on.base_poses])
    p_off = np.array([[p.x, p.y, p.yaw] for p in off.base_poses])
    assert _reached(passage, p_on) >= _reached(passage, p_off) + 0.2
    assert on.metrics.n_on_dug_ground == 0 and off.metrics.n_on_dug_ground == 0


def test_passage_narrower_than_the_footprint_gets_no_stand_inside():
    dig, obstacles, passage = _passage_site(width=3.4)
    plan = plan_areas(dig, M, PlannerConfig(), obstacles=obstacles)
    inside = [p for p in plan.base_poses if passage.buffer(-0.01).contains(shapely.Point(p.x, p.y))]
    assert inside == []
    assert any("undug" in w or "reach" in w for w in plan.warnings) or _reached(passage, np.array([[p.x, p.y, p.yaw] for p in plan.base_poses])) > 0


__all__ = ["Polygon"]  # re-exported for readers of the fixtures
