"""NavigationConfig: the options of the navigation planner between base poses (paper §IV-B, eq. 9).

The cost of a motion between states ``s1`` and ``s2`` (eq. 9) is

    c(s1, s2) = α_n·d(s1, s2) + ∫ β_n·mean_F exp(−γ_n·sdf_dug) ds

with ``d`` the Reeds–Shepp length, ``mean_F`` the mean over the cells under the
machine's footprint and ``sdf_dug`` the signed distance (m) to the ground dug so
far. The state term is integrated along the motion (trapezoid over its end states)
so a path's cost does not depend on how many vertices RRT* splits it into.

A YAML file's ``navigation:`` section overrides these (``sitemap plan --config FILE``).
"""

from __future__ import annotations

from pydantic import BaseModel, Field


class NavigationConfig(BaseModel):
    # eq. 9 weights
    alpha_n: float = Field(10.0, ge=0, description="cost per metre of path")
    beta_n: float = Field(5.0, ge=0, description="cost per metre of driving right beside dug ground")
    gamma_n: float = Field(0.7, ge=0, description="decay of the dug-ground term per metre of clearance")

    turning_radius_m: float | None = Field(None, gt=0, description="Reeds–Shepp turning radius; None = the machine profile's")
    seed: int = Field(42, ge=0, description="OMPL's RNG seed, set once per process (recorded in paths.json)")

    # RRT*: up to `trials` independent runs a leg (the paper's 10); each stops when the
    # best cost improved by less than `converge_rel` over the last `converge_iterations`
    # iterations, or after `max_iterations`: both count iterations, so a leg's path is the
    # same on any machine. `time_budget_s` (CPU time) is a safety net only (a leg records
    # the trials it stopped in `time_capped`; those depend on the CPU's speed).
    trials: int = Field(10, ge=1, le=10)
    max_iterations: int = Field(1500, ge=10)
    converge_iterations: int = Field(300, ge=10)
    converge_rel: float = Field(0.01, ge=0)
    time_budget_s: float = Field(30.0, gt=0, description="safety cap per trial, CPU seconds of the planning thread (counted in time_capped)")
    k_nearest: bool = Field(
        False, description="RRT* rewires to its k nearest neighbours (OMPL's default) instead of those within its shrinking radius (fewer candidates: faster)"
    )
    range_m: float = Field(3.0, gt=0, description="RRT* extension length (short edges: fewer Python validity calls, better in narrow passages)")
    # Legs RRT* did not solve go to RRT-Connect (planning.navigation.connect): boxed-in
    # stands leave through narrow many-cusp manoeuvres a bidirectional search finds.
    connect_trials: int = Field(3, ge=0, le=10, description="RRT-Connect trials after the RRT* trials failed (0: none)")
    connect_checks: int = Field(20000, ge=100, description="validity checks an RRT-Connect trial may spend (counted, so a trial is the same on any machine)")
    connect_range_m: float = Field(1.0, gt=0, description="RRT-Connect extension length (short: the manoeuvres between walls)")
    replan_alternatives: int = Field(
        2,
        ge=0,
        le=2,
        description="a plan with a leg no path drives is planned again at up to this many next-ranked θ (coverage.leg_feedback; 0: never)",
    )
    direct_first: bool = Field(True, description="use the obstacle-free Reeds–Shepp curve when it is valid (the length lower bound)")

    # Geometry of the checks
    check_step_m: float = Field(0.1, gt=0, description="motions are checked at states this far apart (the path again at recheck_step_m)")
    recheck_step_m: float = Field(0.05, gt=0, description="a trial's final path is re-validated at this step")
    interpolation_m: float = Field(0.25, gt=0, le=0.25, description="spacing of the output states")
    dug_tolerance_m: float = Field(
        0.15, ge=0, description="the footprint (no margin) may reach this far into dug ground (its edge on the pit's crest); at least one grid cell diagonal"
    )
    cost_sample_m: float = Field(0.5, gt=0, description="spacing of the footprint cells averaged in the dug-ground term")
    region_margin_m: float = Field(20.0, gt=0, description="the state space is the poses' bounding box grown by this (clipped to the map)")
    # Trial k samples the box grown by region_margins_m[k] (the last entry repeats, capped
    # at region_margin_m): most legs are local, and a small box puts RRT*'s samples where
    # the manoeuvre is; later trials widen it for detours.
    region_margins_m: list[float] = Field(default_factory=lambda: [5.0, 5.0, 10.0, 10.0, 20.0])
    # The boundary band (mask code 5, 0.5 m outside each dig edge) bans dumping; the global
    # planner's stands stand on it to dig the edge, so blocking it strands them.
    block_boundary: bool = Field(False, description="treat the boundary band (mask code 5) as no-drive")
    # The simulated surface (`sitemap excavate --paths`, planning.navigation.surface)
    pile_height_m: float = Field(0.2, gt=0, description="soil raised more than this above the site's elevation is a pile: blocked")
    dug_depth_m: float = Field(0.05, gt=0, description="ground lowered more than this is dug ground")
    direct_margin_m: float = Field(2.0, gt=0, description="the direct curve is tried on the poses' box grown by this (a small map)")
