"""The areas stage: the dig ground in the planner's local frame, split into connected dig areas.

Every later stage works on :class:`LocalSite`: coordinates relative to the dig
ground's rounded centre (shapely's overlays are exact to far more digits there),
the dig areas outside the obstacles (:func:`planning.coverage.areas.dig_areas`), and
the ground no stand may touch as one blocker.
"""

from __future__ import annotations

from dataclasses import dataclass

import shapely
from shapely import affinity
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from planning.config import PlannerConfig
from planning.coverage import PlanningInfeasible
from planning.coverage.areas import dig_areas
from planning.coverage.collision import Blocker
from planning.coverage.dumping import DumpReach
from planning.workspace import pose_spacing
from sitemap.machine import MachineProfile


@dataclass(frozen=True)
class LocalSite:
    """The decomposition stage's product: the site in the planner's local frame (the dig
    ground's centre ``(ox, oy)`` subtracted, so shapely works on small numbers)."""

    ox: float
    oy: float
    dig: BaseGeometry  # what must be dug
    areas: list[Polygon]  # its connected parts outside the obstacles (larger than min_area_m2)
    static_parts: list[BaseGeometry]  # obstacles, no-drive ground, dump areas unless stood on
    static: Blocker  # the same as one blocker (never stand there)
    dump: DumpReach | None  # permanent dump areas (the dumping constraint), None = off


def _shift(g: BaseGeometry | None, dx: float, dy: float) -> BaseGeometry | None:
    if g is None or g.is_empty:
        return None
    return affinity.translate(g, dx, dy)


def local_site(
    dig: BaseGeometry,
    machine: MachineProfile,
    config: PlannerConfig,
    obstacles: BaseGeometry | None,
    dump: BaseGeometry | None,
    no_drive: BaseGeometry | None,
    cut_depth_m: float | None = None,
) -> LocalSite:
    """The site in the local frame; PlanningInfeasible if nothing is left to dig."""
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
    static = Blocker(shapely.GeometryCollection(static_parts) if static_parts else None)
    dumpr = None
    if dump_l is not None:
        c = config
        dumpr = DumpReach(
            machine, dump_l, c.max_lane_extension_m, pose_spacing(machine) / 4, c.dump_last_stands, c.dump_min_area_m2, cut_depth_m or 0.0, c.dump_room_height_m
        )
    return LocalSite(ox, oy, dig_l, areas, static_parts, static, dumpr)


__all__ = ["LocalSite", "local_site"]
