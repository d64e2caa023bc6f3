"""Offline excavation: the local planner driven over the soil simulation, pose by pose.

``excavate(site, inputs, machine, config, seed)`` starts from the site's surface,
asks :class:`planning.local.planner.LocalPlanner` for actions and applies them with
:mod:`planning.soil` (a dig on the planner's view: the bucket cuts the pose's patch
only, never ground left for a later pose or under a future stand). It returns one
:class:`PoseRecord` per base pose and the final soil state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from planning.local.config import LocalPlannerConfig
from planning.local.mask import DIG, DUMP, NEUTRAL, OUTSIDE, SiteInputs, Workspace
from planning.local.plan_inputs import PoseInputs
from planning.local.planner import Action, LocalPlanner
from planning.soil import SoilState, apply_dump, apply_scoop
from planning.workspace import footprint_polygon
from sitemap.machine import MachineProfile

STAND_TOLERANCE = 1e-3  # m: a stand is on a pile / on dug ground beyond this change of its ground
SURFACE = {OUTSIDE: "outside", DUMP: "permanent", NEUTRAL: "neutral", DIG: "temporary"}  # DIG: dig ground a later pose digs


@dataclass
class PoseRecord:
    index: int
    pose: tuple[float, float, float]
    zones: list[dict[str, Any]]
    actions: list[dict[str, Any]] = field(default_factory=list)
    dug_m3: float = 0.0
    dumped_m3: dict[str, float] = field(default_factory=dict)  # per dump zone
    dumped_on_m3: dict[str, float] = field(default_factory=dict)  # per surface: permanent, neutral, outside
    rehandled_m3: float = 0.0  # dumped soil this pose scooped again (temporary soil on its patch, neutral soil)
    carried_m3: float = 0.0  # temporary soil waiting on dig ground of later poses when the pose ended
    scoops: int = 0
    refinements: int = 0
    cycles: int = 0
    time_s: float = 0.0
    reason: str = "complete"
    zone_endings: dict[str, str] = field(default_factory=dict)
    left_m3: float = 0.0  # patch soil still above target + tolerance when the pose ended
    stood_on_pile: bool = False
    stood_on_dug: bool = False
    compute_s: float = 0.0


@dataclass
class ExcavationResult:
    records: list[PoseRecord]
    state: SoilState
    seed: int
    compute_s: float
    frames: list[np.ndarray] = field(default_factory=list)
    cpu_s: float = 0.0  # CPU time of this process (the machine may be shared: wall time is not the cost)


def _stand_check(site: SiteInputs, state: SoilState, machine: MachineProfile, pose) -> tuple[bool, bool]:
    fp = footprint_polygon(machine, *pose, margin=False)
    xmin, ymin, xmax, ymax = fp.bounds
    rs, cs = state.window(xmin, ymin, xmax, ymax)
    inside = shapely.contains_xy(fp, site.X[rs, cs], site.Y[rs, cs])
    with np.errstate(invalid="ignore"):
        d = (state.elevation[rs, cs] - site.elevation0[rs, cs])[inside]
    d = d[np.isfinite(d)]
    return bool(np.any(d > STAND_TOLERANCE)), bool(np.any(d < -STAND_TOLERANCE))


def _zone_summaries(machine: MachineProfile, ws: Workspace, planner: LocalPlanner) -> list[dict]:
    """Per machine zone: its cells in the workspace, what it may dig and dump, the volume to dig."""
    zones = []
    for z in machine.zones:
        cells = ws.zones[z.name]
        zones.append(
            {
                "name": z.name,
                "dig": bool(z.dig),
                "dump": bool(z.dump),
                "cells": int(cells.sum()),
                "dig_cells": int((cells & ws.patch).sum()),
                "dump_cells": int((cells & ws.soil_allowed).sum()) if z.dump else 0,
                "volume_to_dig_m3": round(planner.pose.volume0.get(z.name, 0.0), 4),
            }
        )
    return zones


def _apply_dig(rec: PoseRecord, a: Action, planner: LocalPlanner, state: SoilState) -> None:
    """Simulate a scoop or refinement sweep and record it on the pose."""
    s = a.scoop
    # Dumped soil is the loose layer and a scoop takes it first: what the scoop removes of
    # it is re-handled soil, the rest is design cut.
    reach = s.sweep.length + s.sweep.width + 1.0
    rs, cs = state.window(s.sweep.x0 - reach, s.sweep.y0 - reach, s.sweep.x0 + reach, s.sweep.y0 + reach)
    loose0 = float(state.loose[rs, cs].sum())
    got = apply_scoop(planner.dig_state(state), a.scoop)
    planner.executed(got.volume_m3)
    loose_taken = min(max((loose0 - float(state.loose[rs, cs].sum())) * state.cell_area, 0.0), got.volume_m3)
    rehandled = got.volume_m3 if a.rehandle else loose_taken
    rec.actions.append(
        {
            "type": "scoop" if a.kind == "scoop" else "refinement",
            "zone": a.zone,
            "entry_xy": [float(s.start[0]), float(s.start[1])],
            "r_m": float(s.r),
            "theta_rad": float(s.theta),
            "volume_m3": float(got.volume_m3),
            "duration_s": float(a.duration_s),
            "rehandle": bool(a.rehandle),
            "rehandled_m3": float(rehandled),
        }
    )
    if a.kind == "scoop":
        rec.scoops += 1
    else:
        rec.refinements += 1
    rec.cycles += 1
    rec.rehandled_m3 += rehandled
    rec.dug_m3 += got.volume_m3 - rehandled


def _apply_dump(rec: PoseRecord, a: Action, site: SiteInputs, state: SoilState, machine: MachineProfile, cfg: LocalPlannerConfig) -> None:
    """Put a dump's soil on the ground and record where it went."""
    if a.deposit is not None:  # the planner simulated this very dump to check it spills nowhere
        rs, cs, h_new, loose_new = a.deposit
        state.elevation[rs, cs] = h_new
        state.loose[rs, cs] = loose_new
    else:
        apply_dump(state, a.point[0], a.point[1], a.heading, a.volume_m3, machine.digging.bucket_width, cfg.soil)
    (r,), (c,) = site.grid.rowcol(np.array([a.point[0]]), np.array([a.point[1]]))
    surface = "returned" if a.reason else SURFACE.get(int(site.mask[r, c]), "other")
    rec.actions.append(
        {
            "type": "dump",
            "zone": a.zone,
            "point_xy": [a.point[0], a.point[1]],
            "volume_m3": float(a.volume_m3),
            "surface": surface,
            "duration_s": float(a.duration_s),
            "rehandle": bool(a.rehandle),
        }
    )
    if a.reason:  # the soil went back into its cut: that dig did not happen
        rec.actions[-1]["note"] = a.reason
        dig = next((x for x in reversed(rec.actions[:-1]) if x["type"] != "dump"), None)
        back = min(dig["rehandled_m3"], a.volume_m3) if dig is not None else 0.0
        rec.rehandled_m3 = max(rec.rehandled_m3 - back, 0.0)
        rec.dug_m3 = max(rec.dug_m3 - (a.volume_m3 - back), 0.0)
    key = a.zone or "none"
    rec.dumped_m3[key] = rec.dumped_m3.get(key, 0.0) + a.volume_m3
    rec.dumped_on_m3[surface] = rec.dumped_on_m3.get(surface, 0.0) + a.volume_m3


def _close_pose(
    rec: PoseRecord, ws: Workspace, planner: LocalPlanner, site: SiteInputs, state: SoilState, cfg: LocalPlannerConfig, area: float, last: bool
) -> None:
    """How each zone ended, the volume left above target in the patch, the pose change time."""
    rec.zone_endings = {k: (v.ended or "not_reached") for k, v in planner.pose.zones.items()}
    rs, cs = ws.window
    with np.errstate(invalid="ignore"):
        d = state.elevation[rs, cs] - site.target[rs, cs]
    left = planner.pose.patch0 & (d > cfg.dig_tolerance)
    rec.left_m3 = float(np.where(left, d, 0.0).sum() * area)
    rec.carried_m3 = float(state.loose[site.dig].sum() * area)
    if not last:
        rec.time_s += cfg.pose_change_time_s


def excavate(
    site: SiteInputs,
    inputs: PoseInputs,
    machine: MachineProfile,
    config: LocalPlannerConfig | None = None,
    seed: int = 0,
    until_pose: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    frame_step: int = 0,
    on_pose: Callable[[int, np.ndarray], None] | None = None,
) -> ExcavationResult:
    """Run the plan's poses ``0..until_pose`` (default: all) in simulation.

    ``on_pose(i, elevation)`` is called after pose ``i`` with the surface it left (the
    navigation re-plans the leg to the next pose on it; the array is the live state)."""
    cfg = config or LocalPlannerConfig()
    t_start = time.perf_counter()
    c_start = time.process_time()
    state = SoilState(site.grid, site.elevation0.copy(), site.target.copy(), np.zeros(site.grid.shape))
    planner = LocalPlanner(site, inputs, machine, cfg, seed)
    n = len(inputs.poses) if until_pose is None else min(len(inputs.poses), until_pose + 1)
    area = site.grid.resolution**2
    records: list[PoseRecord] = []
    frames: list[np.ndarray] = []
    for i in range(n):
        t0 = time.perf_counter()
        pose = tuple(float(v) for v in inputs.poses[i])
        pile, dug = _stand_check(site, state, machine, pose)
        ws = planner.begin_pose(i, state.elevation)
        rec = PoseRecord(i, pose, _zone_summaries(machine, ws, planner), stood_on_pile=pile, stood_on_dug=dug)
        while True:
            a = planner.next_action(state.elevation)
            if a.kind == "done":
                rec.reason = a.reason or "complete"
                break
            if a.kind in ("scoop", "refine"):
                _apply_dig(rec, a, planner, state)
            else:
                _apply_dump(rec, a, site, state, machine, cfg)
            rec.time_s += a.duration_s
        _close_pose(rec, ws, planner, site, state, cfg, area, last=i + 1 >= n)
        rec.compute_s = time.perf_counter() - t0
        records.append(rec)
        if on_pose is not None:
            on_pose(i, state.elevation)
        if frame_step > 0:  # decimated elevation after the pose, for the animation
            frames.append(state.elevation[::frame_step, ::frame_step].astype(np.float32))
        if progress is not None:
            progress(i + 1, n)
    return ExcavationResult(records, state, int(seed), time.perf_counter() - t_start, frames, time.process_time() - c_start)
