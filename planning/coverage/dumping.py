"""Step 7: the dumping constraint (paper §III-B6).

Before the machine leaves a lane, the lane's soil goes to a permanent dump area.
The machine digs ahead and retreats, so its soil flows along the lane behind it
(on ground later stands dig, planning.local's temporary soil) and reaches the dump
only from the lane's *last* stands: one of the last ``dump_last_stands`` stands in
driving order (``PlannerConfig.dump_last_stands``, 1 = the paper's rule; 0 = any
stand, which lets a lane start at the dump and carry its soil away from it) must
have dump zones (``dump=True`` in the machine profile: front and back sides)
covering at least ``PlannerConfig.dump_min_area_m2`` of the dump area. If none
does, the lane is extended past its last pose, in its driving direction and in
steps of a quarter pose spacing up to ``max_lane_extension_m``, as long as the
footprint stays clear; the first extended stand that reaches a dump area fixes
``Lane.extended_m`` and ``Lane.dump_point``. Otherwise the lane - and with it the
candidate (start corner, orientation) - is infeasible. With a cut depth known the
result also carries the lane's soil beyond the dump room there (``overflow_m3``,
the optional eq. 3 term ``c_soil``; :mod:`planning.coverage.soil_room`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.coverage.collision import Blocker, Footprints
from planning.coverage.lanes import to_lane_frame
from planning.workspace import zone_polygon
from sitemap.machine import MachineProfile


@dataclass
class DumpResult:
    feasible: bool
    extended_m: float = 0.0
    point: tuple[float, float] | None = None  # lane frame
    room_m2: float = 0.0  # dump area inside the dump zones of the reaching stand
    overflow_m3: float = 0.0  # the lane's soil beyond that room (soil_room.py's estimate; 0 without a cut depth)


class DumpReach:
    """Tests whether lane-frame poses reach a permanent dump area with a dump zone."""

    def __init__(
        self,
        machine: MachineProfile,
        dump: BaseGeometry | None,
        max_extension: float,
        step: float,
        last_stands: int = 1,
        min_area: float = 0.0,
        cut_depth: float = 0.0,
        room_height: float = 1.5,
    ) -> None:
        self.machine = machine
        self.last_stands = last_stands
        self.min_area = min_area
        self.cut_depth = cut_depth  # mean design cut (m): a lane's soil is its covered area times it
        self.room_height = room_height  # m of soil the dump takes inside the zones
        self.zones = [z for z in machine.zones if z.dump]
        self.reach = max((z.r_max for z in self.zones), default=0.0)
        self.dump = None if dump is None or dump.is_empty else dump
        self.max_extension = max_extension
        self.step = step
        self._rot: dict[float, BaseGeometry] = {}

    @property
    def active(self) -> bool:
        return self.dump is not None

    def _frame(self, alpha: float) -> BaseGeometry:
        key = round(alpha % (2 * math.pi), 12)
        g = self._rot.get(key)
        if g is None:
            g = to_lane_frame(self.dump, alpha)
            shapely.prepare(g)
            self._rot[key] = g
        return g

    def first_reaching(self, alpha: float, u: np.ndarray, v: float, yaw: float) -> tuple[int, tuple[float, float], float] | None:
        """Index of the first pose (in the given order) whose dump zones cover at least
        ``min_area`` of the dump area (a sliver takes no pile), a point of it there and that area."""
        if len(u) == 0 or not self.zones:
            return None
        g = self._frame(alpha)
        pts = shapely.points(np.column_stack([u, np.full_like(u, v)]))
        near = np.flatnonzero(shapely.distance(g, pts) <= self.reach)
        for i in near:
            hits = [shapely.intersection(g, zone_polygon(z, float(u[i]), v, yaw, resolution=12)) for z in self.zones]
            hits = [h for h in hits if not h.is_empty]
            if not hits or sum(h.area for h in hits) < self.min_area:
                continue
            rp = max(hits, key=lambda h: h.area).representative_point()
            return int(i), (float(rp.x), float(rp.y)), float(sum(h.area for h in hits))
        return None

    def check(
        self,
        alpha: float,
        u: np.ndarray,
        v: float,
        yaw: float,
        direction: int,
        footprints: Footprints,
        blockers: list[Blocker],
        covered_m2: float = 0.0,
    ) -> DumpResult:
        """Dump reach of a lane's last stands (driving order), extending the lane where
        needed; ``covered_m2``: the lane's dug area, for the soil beyond the dump room."""
        tail = u if self.last_stands <= 0 else u[-self.last_stands :]
        hit = self.first_reaching(alpha, tail[::-1], v, yaw)  # the latest stand that reaches
        if hit is not None:
            return self._result(0.0, hit, covered_m2)
        if len(u) == 0 or self.max_extension <= 0:
            return DumpResult(False)
        k = np.arange(1, int(math.floor(self.max_extension / self.step + 1e-9)) + 1)
        ext = k * self.step
        cand = u[-1] + direction * ext
        boxes = footprints.boxes(cand, v)
        blocked = np.zeros(len(cand), dtype=bool)
        for b in blockers:
            blocked |= b.hits_boxes(alpha, boxes)
        free = len(cand) if not blocked.any() else int(np.argmax(blocked))  # can't drive through a blocked stand
        if free == 0:
            return DumpResult(False)
        hit = self.first_reaching(alpha, cand[:free], v, yaw)
        if hit is None:
            return DumpResult(False)
        return self._result(float(ext[hit[0]]), hit, covered_m2)

    def _result(self, extended: float, hit: tuple[int, tuple[float, float], float], covered_m2: float) -> DumpResult:
        over = max(0.0, covered_m2 * self.cut_depth - hit[2] * self.room_height)
        return DumpResult(True, extended, hit[1], hit[2], over)


__all__ = ["DumpReach", "DumpResult"]
