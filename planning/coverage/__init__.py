"""The global coverage planner (paper §III-B), one stage a module.

local_site (areas) -> per area: orientation (θ search, step 6) over theta_plan
(decomposition, quotient_graph, spanning_tree, lanes + collision + dumping +
corner_dp: steps 2-5, 7), scored by objective (eq. 3) and repaired by repair ->
area_order -> cross_area -> final_audit (sequence, dug_ground, gap_stands) ->
assembly. :func:`planning.coverage.planner.plan_areas` and ``plan_site`` run them.
"""

from __future__ import annotations


class PlanningInfeasible(Exception):
    """No candidate (orientation, start corner, lane pattern) satisfies the constraints of an area."""

    def __init__(self, area_id: int, lane_id: int | None, constraint: str, message: str) -> None:
        self.area_id = area_id
        self.lane_id = lane_id
        self.constraint = constraint
        self.message = message
        # The area's outline in the site CRS, set by the planner where it knows it: the
        # pipeline names the drawn placemark(s) under it (the planner only numbers areas).
        self.polygon = None
        lane = f", lane {lane_id}" if lane_id is not None else ""
        super().__init__(f"area {area_id}{lane}: {constraint} constraint: {message}")


__all__ = ["PlanningInfeasible"]
