"""LocalPlannerConfig: the parameters of the local excavation planner (paper §III-D, §IV-C).

Paper values where the paper gives one (completion criteria, eq. 6 alpha, eq. 8
weights); the rest are this project's choices, named in the comment.
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from planning.soil import SoilConfig


class LocalPlannerConfig(BaseModel):
    # Excavation mask (§III-D-1)
    dig_tolerance: float = Field(0.03, ge=0)  # m: a dig cell is still to dig while current - target exceeds this
    # Completion of a dig zone (§III-D-2): fewer than 10 % of its cells more than 0.1 m
    # off target AND less than 8 % of its initial volume left.
    zone_off_threshold: float = Field(0.1, gt=0)  # m
    zone_cells_off_fraction: float = Field(0.10, ge=0, le=1)
    zone_volume_left_fraction: float = Field(0.08, ge=0, le=1)
    # Dump zone (eq. 6): mean SDF to the nearest permanent dump + alpha * (|x_dig - x_dump| / R_max)^2
    alpha_zone: float = Field(4.0, ge=0)
    # Dump point (eq. 8): alpha_d * (bucket filter * dirt height) + beta * SDF + gamma * |x - x_dig|
    alpha_d: float = Field(1.0, ge=0)
    beta: float = Field(0.1, ge=0)
    gamma: float = Field(0.05, ge=0)
    max_pile_height: float = Field(1.5, gt=0)  # m of dumped soil a dump point may already carry (project choice)
    deposit_clearance: float = Field(1.5, ge=0)  # m a dump point keeps from cells soil must not reach (project choice)
    dump_attempts: int = Field(6, ge=1)  # dump points tried when the pile would spill onto forbidden cells
    # State machine corner cases (§IV-C)
    min_scoop_volume: float = Field(0.02, ge=0)  # m3: a scoop removing less does not count as progress
    no_progress_cycles: int = Field(3, ge=1)  # K: a zone ends after this many scoops in a row without progress
    max_cycles_per_pose: int = Field(600, ge=1)
    refinement_passes: int = Field(2, ge=0)  # grading passes over each dug zone at the end of a pose
    # Temporary soil (the paper's soil flow along a lane): soil may wait on dig ground a
    # later pose digs (off every future stand and corridor); that pose digs it again with
    # its patch. False: the strict rule, soil never lands on a dig cell.
    temporary_dump: bool = True
    temporary_runout: bool = True  # temporary piles keep the run-out of the ground dug before them (planner._runout_clear)
    temporary_edge: bool = True  # temporary piles keep the clearance from the dig area's edge too
    temporary_clearance: float = Field(0.5, ge=0)  # m a dump point on temporary ground keeps from cells soil must not reach
    # Eq. 6/8 on temporary ground: instead of the SDF to the permanent dump (the soil moves
    # again) a cost of temporary_cost_m plus temporary_pose_cost_m per pose until the cell's
    # digger comes (the later it is dug, the fewer times the soil is handled). Project choice.
    temporary_cost_m: float = Field(20.0, ge=0)
    temporary_pose_cost_m: float = Field(2.0, ge=0)
    rehandle: bool = True  # move soil from neutral ground on to a permanent dump once one is in reach
    rehandle_min_thickness: float = Field(0.05, ge=0)  # m of loose soil on neutral ground worth re-handling
    # Time estimate
    dump_time_s: float = Field(2.0, ge=0)  # bucket opening and shaking at the dump point
    pose_change_time_s: float = Field(30.0, ge=0)  # driving to the next base pose (project estimate)
    soil: SoilConfig = Field(default_factory=SoilConfig)
