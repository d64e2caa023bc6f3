"""PlannerConfig: the global coverage planner's options, with presets for eq. 3's weights.

All lengths in metres, areas in m², angles in degrees where the name says ``_deg``.
A YAML file's ``plan:`` section overrides these (``sitemap plan --config FILE``);
``preset`` picks the cost weights of eq. 3 and explicit ``c_*`` values override them.

eq. 3: ``J(θ) = c_ax·|θ − φ| + c_p·L_p + c_n·N_w − c_a·A_c``, with J in metres of
driving: ``c_p`` = 1 per metre of path, ``c_n`` the path-metre equivalent of one
more workspace (a stand costs minutes of digging, so it outweighs several metres
of driving), ``c_a`` per m² covered (a missed m² must cost more than any pose or
path saving that causes it), ``c_ax`` per radian away from the main axis φ.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, model_validator

PRESETS: dict[str, dict[str, float]] = {
    # Bulk pits: orientation is free, the fewest stands and the shortest path win.
    "bulk": {"c_ax": 2.0, "c_p": 1.0, "c_n": 10.0, "c_a": 5.0},
    # Trenches: lanes along the trench axis matter more than a few metres or stands.
    "trench": {"c_ax": 200.0, "c_p": 1.0, "c_n": 10.0, "c_a": 5.0},
}

Subroutine = Literal["along", "across", "along_oneway", "across_oneway"]


class PlannerConfig(BaseModel):
    preset: Literal["bulk", "trench"] = "bulk"
    c_ax: float | None = Field(None, ge=0, description="weight of |θ − φ| (m/rad); None = preset")
    c_p: float | None = Field(None, ge=0, description="weight of path length L_p (per m); None = preset")
    c_n: float | None = Field(None, ge=0, description="weight of the number of workspaces N_w (m per pose); None = preset")
    c_a: float | None = Field(None, ge=0, description="weight of the covered area A_c (m per m²); None = preset")

    # Outer optimisation of the coverage orientation θ (eq. 3)
    optimize_orientation: bool = True  # False: θ = φ, the area's main axis (the paper's ablation)
    theta_step_deg: float = Field(15.0, gt=0, le=90)  # coarse sampling of [0°, 180°) (plus φ and φ + 90°)
    theta_refine_deg: float = Field(3.0, ge=0)  # then refine around the best coarse θ at this step (0 = off)
    # An orientation is cut short once a lower bound of its J (the cells planned so far
    # plus a geometric bound of the rest) exceeds the J of this many better ones; the
    # dig-order repair plans a cut one in full if it gets that far down the ranking, so
    # the chosen plan is the exhaustive search's (≥ 3: the three best θ, the cross-area
    # re-plans' hints, too). 0 = no cut, the default: the bound is loose on real sites
    # (lane ends, obstacles), so cuts come late - 0-3 % fewer footprint tests at 1 on
    # the benchmark subset, about what the bounds cost (bench/theta_cut.md).
    theta_prune_rank: int = Field(0, ge=0)

    # Corner DP (eq. 2)
    turn_cost_m: float | None = Field(None, ge=0, description="path-metre cost of a lane turn; None = machine profile")
    subroutines: list[Subroutine] = Field(default_factory=lambda: ["along", "across", "along_oneway"])
    flip_last_lane: bool = True  # also try the last lane of a cell in the flipped direction (Fig. 7)
    truncate_blocked_lane_ends: bool = True  # drop end poses that would collide, instead of rejecting the lane
    cell_axis_lanes: bool = True  # a cell no θ / θ + 90° lane fits in gets lanes along its own main axis
    shift_lanes: bool = True  # also try lanes shifted sideways within their dig width (stand beside narrow cells)
    min_cell_area_m2: float = Field(20.0, ge=0)  # smaller Boustrophedon cells are merged into a neighbour
    lane_sample_m: float = Field(0.2, gt=0)  # lateral sampling of a cell's cross-sections when placing poses
    detour_factor: float = Field(1.0 + 3.141592653589793 / 2, ge=1.0)  # transition crossing dug ground: straight length × this

    # Extra stands for patches of ground no dig zone reaches (lane ends against walls),
    # each worth it by eq. 3's weights (it digs at least c_n / c_a m²).
    coverage_stands: bool = True
    # ... and, once every area is planned, stands anywhere on the site for the ground no
    # dig zone reaches (gaps the areas' sweeps leave: oblique streets, passages).
    gap_stands: bool = True
    gap_stands_per_ha: float = Field(100.0, ge=0)  # at most this many gap stands a hectare of dig area (at least 200)
    # The exact dug-ground test: zones of earlier stands grown, of later ones shrunk by
    # this (≥ the half diagonal of coverage_sample_m: then no finer raster finds a stand
    # on dug ground the grid missed); footprint (no safety margin) shrunk by the other.
    dug_check_margin_m: float = Field(0.1, ge=0)
    dug_check_sure_margin_m: float = Field(0.0, ge=0)
    dug_check_shrink_m: float = Field(0.1, ge=0)
    # The final audit of the whole sequence in the plane (no grid): residues of dug
    # ground under a stand thinner than twice this are float noise; at most this many
    # closing stands are added for what it finds.
    dug_audit_tolerance_m: float = Field(0.001, gt=0)
    dug_audit_max_stands: int = Field(40, ge=0)
    verify_max_thetas: int = Field(8, ge=1)  # best orientations tried against the exact dug-ground test
    verify_max_rounds: int = Field(30, ge=0)  # DP re-runs per orientation after ruling out offending patterns

    # Spanning tree (step 4)
    milp_max_cells: int = Field(30, ge=1)  # exact integer program up to this many cells, DFS-tree fallback beyond
    milp_max_edges: int = Field(150, ge=1)  # ... and this many quotient-graph edges (both directions)
    milp_time_limit_s: float = Field(1.0, gt=0)  # HiGHS time limit; the best tree found so far (or the DFS tree) is used

    # Dumping constraint (§III-B6)
    max_lane_extension_m: float = Field(15.0, ge=0)  # how far a lane may be extended to reach a permanent dump
    # Which stands must reach the dump: one of the lane's last N in driving order. The soil
    # flows behind the retreating machine, so only the last stands can put it on the dump
    # before the lane is left (1: the paper's rule); 0 = any stand of the lane.
    dump_last_stands: int = Field(1, ge=0)
    # ... with at least this much of the dump area inside its dump zones: a zone that only
    # grazes the dump holds no pile (a bucket's pile with its repose slopes is about 2 m²).
    dump_min_area_m2: float = Field(2.0, ge=0)
    # Height of soil the dump takes within the dump zones of a lane's last stand, for the
    # lane-soil check (planning/coverage/soil_room.py): the local planner's max_pile_height.
    dump_room_height_m: float = Field(1.5, gt=0)
    # eq. 3 plus this per m³ of a lane's soil beyond the dump room of its last stand (its
    # covered area times the mean cut depth; plan_site knows the depth): layouts whose
    # lanes end where the dump has room win (m per m³). 0 = off.
    c_soil: float = Field(0.0, ge=0)
    drive_on_dump: bool = False  # may base poses stand on permanent dump areas (spoil heaps grow there)?

    # Areas from the raster
    min_area_m2: float = Field(1.0, ge=0)  # dig areas smaller than this are dropped (with a warning)
    simplify_tolerance_m: float | None = Field(None, ge=0)  # polygon simplification; None = one grid cell
    site_margin_m: float = Field(5.0, ge=0)  # plan_site: drive margin around reach + footprint + lane extension read from site.tif
    # plan_site: scan shadows (no elevation data) enclosed by drivable ground within this
    # radius may be stood over (a track spans them); larger unknown ground never. 0 = strict.
    bridge_scan_gaps_m: float = Field(0.3, ge=0)
    coverage_sample_m: float = Field(0.25, gt=0)  # grid of test points for the reported strict coverage

    @model_validator(mode="after")
    def _fill_preset(self) -> PlannerConfig:
        for k, v in PRESETS[self.preset].items():
            if getattr(self, k) is None:
                object.__setattr__(self, k, v)
        return self

    @classmethod
    def from_preset(cls, name: str, **overrides) -> PlannerConfig:
        return cls(preset=name, **overrides)

    def weights(self) -> dict[str, float]:
        return {"c_ax": float(self.c_ax), "c_p": float(self.c_p), "c_n": float(self.c_n), "c_a": float(self.c_a)}
