"""The navigation steps: a drivable path for every leg of the plan (docs/navigation.md).

* :func:`plan_paths` - ``sitemap plan``: each leg with the plan's ground dug before it;
* :func:`surface_legs` / :func:`surface_paths_text` - ``sitemap excavate --paths``: each
  leg again on the simulated surface after its pose (piles and dug ground).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sitemap.errors import SitemapError


class LegChecker:
    """The navigation feedback of ``sitemap plan`` (planning.coverage.leg_feedback): called
    with a plan, plans its legs and returns the undrivable ones; keeps each plan's legs, so
    :func:`plan_paths` does not plan the shipped plan's legs again."""

    def __init__(self, grid: Any, planner_cfg: Any, config: Path | None, ui: Any) -> None:
        from planning.navigation import NavigationConfig, map_from_site_grid
        from sitemap.config import load_model

        self.cfg = load_model(NavigationConfig, config, section="navigation")
        self.nav = map_from_site_grid(
            grid, drive_on_dump=planner_cfg.drive_on_dump, block_boundary=self.cfg.block_boundary, bridge_gaps_m=planner_cfg.bridge_scan_gaps_m
        )
        self.ui = ui
        self.legs: dict[int, list[Any]] = {}  # id(plan) -> its legs

    def __call__(self, plan: Any) -> list[int]:
        return [leg.from_index for leg in self.legs_of(plan) if not leg.result.solved]

    def legs_of(self, plan: Any) -> list[Any]:
        from planning.navigation import plan_legs

        if id(plan) not in self.legs:
            with self.ui.progress() as prog:
                task = prog.add_task("navigation", total=max(len(plan.base_poses) - 1, 0))
                self.legs[id(plan)] = plan_legs(plan, self.nav, self.cfg, on_leg=lambda leg: prog.advance(task))
        return self.legs[id(plan)]


def plan_paths(
    plan: Any, grid: Any, planner_cfg: Any, config: Path | None, site_tif: Path, allow_partial: bool, ui: Any, checker: LegChecker | None = None
) -> str:
    """Plan every leg (or take those ``checker`` planned), attach the legs and the plan.json
    reference to ``plan``; paths.json's text.

    An unsolved leg raises a one-line SitemapError naming it, unless ``allow_partial``.
    """
    from planning.io.paths_json import paths_doc, paths_text
    from planning.navigation.check import Recheck, recheck_states
    from planning.navigation.planner import seed_ompl

    checker = checker or LegChecker(grid, planner_cfg, config, ui)
    cfg, nav = checker.cfg, checker.nav
    seed = seed_ompl(cfg.seed)
    checked = Recheck()
    legs = checker.legs_of(plan)
    for leg in legs:
        r = leg.result
        if r.solved:
            checked += recheck_states(r.states, nav, leg.dug, plan.machine, leg.dug_tolerance_m, dug_core=leg.dug_core)
        ui.debug(f"leg {leg.from_index} -> {leg.to_index}: {'solved' if r.solved else 'UNSOLVED'} ({r.method or r.reason}), {r.time_s:.2f} s")
    bad = [leg for leg in legs if not leg.result.solved]
    if checked.invalid:
        # The planner's checker is conservative; a re-check failure is a bug, never shipped.
        raise SitemapError(f"navigation re-check found {checked.invalid} invalid state(s) of {checked.states}; no plan written", site_tif)
    if bad and not allow_partial:
        first = bad[0]
        raise SitemapError(
            f"no path for leg {first.from_index} -> {first.to_index} (base poses {first.from_index} and {first.to_index}): {first.result.reason}"
            + (f"; {len(bad) - 1} more unsolved leg(s)" if len(bad) > 1 else "")
            + "; nothing written (--allow-partial writes the plan anyway)",
            site_tif,
        )
    for leg in bad:
        plan.warnings.append(f"no path for leg {leg.from_index} -> {leg.to_index}: {leg.result.reason}")
    dicts = [leg.as_dict() for leg in legs]
    doc = paths_doc(dicts, seed, cfg.model_dump(mode="json"), plan.crs.to_wkt())
    doc["summary"]["recheck"] = {"states": checked.states, "invalid": checked.invalid, "step_m": 0.05}
    plan.legs = dicts
    plan.paths = {"file": "paths.json", "legs": len(legs), "solved": len(legs) - len(bad), "seed": seed}
    solved = len(legs) - len(bad)
    ui.info(
        f"navigation: {solved}/{len(legs)} leg(s) solved, {doc['summary']['length_m']:.1f} m; re-check: {checked.invalid} invalid of {checked.states} states"
    )
    return paths_text(doc)


def surface_legs(plan: Any, grid: Any, elevation0: Any, machine: Any, config: Path | None) -> Any:
    """A :class:`planning.navigation.surface.SurfaceLegs` for ``sitemap excavate --paths``;
    its ``after_pose`` is the simulation's ``on_pose`` callback."""
    import numpy as np

    from planning.config import PlannerConfig
    from planning.navigation import NavigationConfig, map_from_site_grid
    from planning.navigation.surface import SurfaceLegs
    from sitemap.config import load_model

    cfg = load_model(NavigationConfig, config, section="navigation")
    planner_cfg = load_model(PlannerConfig, config, section="plan")
    nav = map_from_site_grid(grid, drive_on_dump=planner_cfg.drive_on_dump, block_boundary=cfg.block_boundary, bridge_gaps_m=planner_cfg.bridge_scan_gaps_m)
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    return SurfaceLegs(nav, np.asarray(elevation0, dtype=np.float64), poses, machine, cfg)


def surface_paths_text(legs: Any, crs_wkt: str, ui: Any) -> str:
    """excavation_paths.json (the paths.json format, ``"surface": "simulated"``); unsolved legs are warned about."""
    from planning.io.paths_json import paths_doc, paths_text
    from planning.navigation.planner import seed_ompl

    if legs.checked.invalid:
        n, of = legs.checked.invalid, legs.checked.states
        raise SitemapError(f"navigation re-check on the simulated surface found {n} invalid state(s) of {of}; nothing written")
    dicts = [leg.as_dict() for leg in legs.legs]
    doc = paths_doc(dicts, seed_ompl(legs.cfg.seed), legs.cfg.model_dump(mode="json"), crs_wkt)
    doc["surface"] = "simulated"
    doc["summary"]["recheck"] = {"states": legs.checked.states, "invalid": legs.checked.invalid, "step_m": 0.05}
    for leg in legs.legs:
        if not leg.result.solved:
            ui.info(f"[yellow]warning:[/yellow] no path on the simulated surface for leg {leg.from_index} -> {leg.to_index}: {leg.result.reason}")
    return paths_text(doc)
