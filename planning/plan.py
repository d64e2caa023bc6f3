"""Plan: what the global planner produces and the execution stack consumes.

Coordinates are in the site's projected CRS (metres, x east, y north); yaw is the
machine's heading in radians, counter-clockwise from the CRS x axis (east). The
serialised form (``plan.json``) adds lat/lon/ellipsoidal height and ECEF for each
base pose and the workspace zones as polygons; its JSON Schema ships in
``planning/schema/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from affine import Affine
from pyproj import CRS
from shapely.geometry import Polygon

from sitemap.machine import MachineProfile

PLAN_SCHEMA_VERSION = "1.2.0"  # 1.2.0: optional `paths` reference to paths.json


@dataclass
class BasePose:
    """A stand of the machine from which it digs its front zone (paper: base pose)."""

    index: int  # position in the global execution order
    x: float
    y: float
    yaw: float  # rad, CCW from east; the machine faces the dig face
    area_id: int
    cell_id: int
    lane_id: int
    drive_direction: str = "backward"  # how the machine moves to the next pose along the lane
    height: float | None = None  # m, WGS84 ellipsoidal ground height at the pose (site elevation), None if unknown


@dataclass
class Lane:
    """A straight run of base poses inside one cell; the machine digs while driving backward along it."""

    id: int
    area_id: int
    cell_id: int
    start: tuple[float, float]
    end: tuple[float, float]
    pose_ids: list[int] = field(default_factory=list)
    flipped: bool = False  # the optional flipped last lane of eq. 2 / Fig. 7
    dump_point: tuple[float, float] | None = None  # permanent-dump spot reachable before leaving the lane
    extended_m: float = 0.0  # how far the lane was extended to reach a dump spot (§III-B6)


@dataclass
class Cell:
    """A Boustrophedon cell of one dig area, with its four extreme points (corners)."""

    id: int
    area_id: int
    polygon: Polygon
    corners: list[tuple[float, float]] = field(default_factory=list)
    visit_order: int = -1  # post-order position; -1 if not visited


@dataclass
class Area:
    """One connected dig area, planned on its own."""

    id: int
    polygon: Polygon
    theta: float  # chosen coverage orientation (rad)
    main_axis: float  # phi: the area's main axis (rad)
    cell_ids: list[int] = field(default_factory=list)
    start_corner: tuple[float, float] | None = None
    cost: dict[str, float] = field(default_factory=dict)  # terms of J(theta), eq. 3
    feasible_start_corners: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class Plan:
    crs: CRS
    grid_transform: Affine
    grid_shape: tuple[int, int]
    machine: MachineProfile
    areas: list[Area] = field(default_factory=list)
    cells: list[Cell] = field(default_factory=list)
    lanes: list[Lane] = field(default_factory=list)
    base_poses: list[BasePose] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    # Navigation (planning.navigation): plan.json's `paths` reference to paths.json, and
    # the legs themselves in paths.json's form (kept in memory for the drawings).
    paths: dict[str, Any] | None = None
    legs: list[dict[str, Any]] = field(default_factory=list)
