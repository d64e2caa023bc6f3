"""Plan: what the global planner produces and the execution stack consumes.

Coordinates are in the site's projected CRS (metres, x east, y north); yaw is the
machine's heading in radians, counter-clockwise from the CRS x axis (east). The
serialised form (``plan.json``) adds lat/lon/ellipsoidal height and ECEF for each
base pose and the workspace zones as polygons; its JSON Schema ships in
``planning/schema/``.

Each base pose carries its **dig patch**: the dig ground it is the last stand to
reach (polygon, and the site grid's cells whose centres lie in it) - the ground the
local planner digs from it. The ground dug before a pose is the union of the
earlier poses' patches (:func:`planning.dig_order.plan.dug_before`); the definition
is in :mod:`planning.dig_order`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import Any

import numpy as np
from affine import Affine
from pyproj import CRS
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from planning.config import PlannerConfig
from sitemap.machine import MachineProfile

PLAN_SCHEMA_VERSION = "1.2.0"  # 1.1.0: per-pose dig_patch; 1.2.0: optional `paths` reference to paths.json


class DriveDirection(StrEnum):
    """How the machine moves from a base pose to the next one along its lane."""

    BACKWARD = "backward"  # the machine digs while backing along the lane
    FORWARD = "forward"  # the lane's last pose: on to the next lane or area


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
    drive_direction: DriveDirection = DriveDirection.BACKWARD  # how the machine moves to the next pose along the lane
    height: float | None = None  # m, WGS84 ellipsoidal ground height at the pose (site elevation), None if unknown
    # The dig ground this pose is the last stand to reach (site CRS; None: not assigned,
    # e.g. a plan.json of schema 1.0.0), and the site grid cells (row, col; K x 2) whose
    # centres lie in it (None without a site grid).
    dig_patch: BaseGeometry | None = None
    dig_cells: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.drive_direction = DriveDirection(self.drive_direction)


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
class PlanMetrics:
    """Summary numbers of a plan (keys carry their unit: _m, _m2, _s; else counts or
    fractions). None: not computed by the planner that made the plan; ``extra`` holds
    any planner-specific numbers."""

    n_areas: int | None = None
    n_cells: int | None = None
    n_lanes: int | None = None
    n_workspaces: int | None = None  # N_w, the number of base poses
    path_length_m: float | None = None  # L_p: lanes, turns and transitions
    turns: int | None = None
    dig_area_m2: float | None = None  # A_d
    covered_area_estimate_m2: float | None = None  # A_c of eq. 3 summed over the areas
    coverage_strict: float | None = None  # dig ground inside some pose's dig zones
    coverage: float | None = None  # dig ground within R_max of some pose (the paper's)
    lane_spacing_m: float | None = None
    pose_spacing_m: float | None = None
    lanes_extended: int | None = None  # lanes extended to reach a dump spot
    n_on_dug_ground: int | None = None  # poses the final audit left on dug ground
    n_gap_stands: int | None = None
    n_dropped_stands: int | None = None
    plan_time_s: float | None = None
    pose_path_length_m: float | None = None  # polyline through the base poses
    S_p: float | None = None  # eq. 10
    S_w: float | None = None  # eq. 11
    S_w_digbench: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The numbers set, flat (``extra`` merged in)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra" and getattr(self, f.name) is not None}
        return out | dict(self.extra)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PlanMetrics:
        known = {f.name for f in fields(cls)} - {"extra"}
        return cls(**{k: v for k, v in d.items() if k in known}, extra={k: v for k, v in d.items() if k not in known})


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
    metrics: PlanMetrics = field(default_factory=PlanMetrics)
    warnings: list[str] = field(default_factory=list)
    config: PlannerConfig | None = None  # the global planner's configuration; None for other planners
    # Navigation (planning.navigation): plan.json's `paths` reference to paths.json, and
    # the legs themselves in paths.json's form (kept in memory for the drawings).
    paths: dict[str, Any] | None = None
    legs: list[dict[str, Any]] = field(default_factory=list)
    # The θ search's best orientations of each dig area (index in the site's areas, not the
    # execution order), best first: a re-plan at the next-ranked θ (planning.coverage.leg_feedback).
    theta_rankings: dict[int, tuple[float, ...]] = field(default_factory=dict, repr=False)
