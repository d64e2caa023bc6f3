"""The local planner's records: the action it returns and its per-pose state machine state."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planning.digging import Motion, Scoop
from planning.local.mask import Workspace

REASONS = ("complete", "no_dump_zone_with_room", "no_scoop_removes_soil", "max_cycles", "nothing_to_dig")


@dataclass
class Action:
    kind: str  # scoop | refine | dump | done
    pose_index: int
    zone: str | None = None
    scoop: Scoop | None = None
    point: tuple[float, float] | None = None  # dump point (site CRS)
    heading: float | None = None  # bucket heading at the dump (rad, CCW from +x)
    volume_m3: float = 0.0
    motion: Motion | None = None  # in-air path: approach before a dig, swing before a dump
    duration_s: float = 0.0
    reason: str | None = None
    rehandle: bool = False  # soil taken from neutral ground (scoop) / going on to the permanent dump
    deposit: tuple | None = None  # dump: (rows, cols, elevation, loose) of the simulated deposit's neighbourhood


@dataclass
class ZoneLog:
    name: str
    role: str  # dig | dump
    cells: int = 0  # cells of the zone in the mask (patch cells for dig zones, usable cells for dump zones)
    volume0_m3: float = 0.0
    ended: str | None = None


@dataclass
class PoseState:
    ws: Workspace
    patch0: np.ndarray  # window
    volume0: dict[str, float]
    zones: dict[str, ZoneLog] = field(default_factory=dict)
    phase: str = "dig"
    zone_i: int = 0
    no_progress: int = 0
    cycles: int = 0
    loaded: float = 0.0
    loaded_rehandle: bool = False
    last_scoop: Scoop | None = None
    bucket: tuple[float, float, float] | None = None  # where the bucket is (x, y, z)
    sweeps: list[Scoop] = field(default_factory=list)
    sweep_k: int = 0
    refine_zone: int = 0
    refine_pass: int = 0
    refine_removed: float = 0.0
    reason: str | None = None
    corner: list[str] = field(default_factory=list)
