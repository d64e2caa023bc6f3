"""Step 7b: the soil a lane carries to its dump against the room there (§III-B6's capacity).

The machine digs ahead and retreats, so what its lane digs and cannot keep beside it
flows behind it and reaches the permanent dump from the lane's last stand (or the
extended end, :mod:`planning.coverage.dumping`). A lane whose soil is more than the
dump room within that stand's dump zones can only be dug if the rest stays on
ground beside the lane (neutral or unconstrained) - the planner does not know that
ground, so it warns with both volumes instead of failing.

Soil: the area of the lane's dig patches (the rule of :mod:`planning.dig_order`)
times the site's mean design cut depth. Room: the area of the permanent dump inside
the dump zones of the lane's end stand times ``PlannerConfig.dump_room_height_m``
(the local planner's piles reach ``max_pile_height``, 1.5 m, and spread onto the dump
beyond the zones).
"""

from __future__ import annotations

from dataclasses import dataclass

import shapely
from shapely.geometry.base import BaseGeometry

from planning.plan import Plan
from planning.workspace import zone_polygon


@dataclass(frozen=True)
class LaneSoil:
    lane: int
    soil_m3: float  # what the lane digs (its stands' dig patches times the cut depth)
    room_m3: float  # dump room within the dump zones of its end stand


def lane_soil(plan: Plan, dump: BaseGeometry, cut_depth_m: float, room_height_m: float) -> list[LaneSoil]:
    """Soil and end-stand dump room of every lane with more than one stand (closing and
    coverage stands are lanes of one stand: their soil is in the lane they close)."""
    zones = [z for z in plan.machine.zones if z.dump]
    shapely.prepare(dump)
    out = []
    for ln in plan.lanes:
        if len(ln.pose_ids) < 2 or ln.dump_point is None:
            continue
        poses = [plan.base_poses[i] for i in ln.pose_ids]
        dug = sum(p.dig_patch.area for p in poses if p.dig_patch is not None)
        last = poses[-1]
        x, y = ln.end  # the extended end when the lane was extended, else the last stand
        reach = shapely.union_all([zone_polygon(z, x, y, last.yaw) for z in zones])
        room = shapely.intersection(reach, dump).area * room_height_m
        out.append(LaneSoil(ln.id, dug * cut_depth_m, room))
    return out


def soil_room_warnings(plan: Plan, dump: BaseGeometry | None, cut_depth_m: float | None, room_height_m: float) -> list[str]:
    """One warning per lane whose soil exceeds the dump room its end stand reaches."""
    if dump is None or dump.is_empty or not cut_depth_m or cut_depth_m <= 0:
        return []
    return [
        f"lane {s.lane} digs about {s.soil_m3:.0f} m3 that flow to its last stand, whose dump zones reach room for "
        f"about {s.room_m3:.0f} m3 of the permanent dump ({room_height_m:g} m high): the rest has to stay on neutral or "
        "unconstrained ground beside the lane"
        for s in lane_soil(plan, dump, cut_depth_m, room_height_m)
        if s.soil_m3 > s.room_m3
    ]


__all__ = ["LaneSoil", "lane_soil", "soil_room_warnings"]
