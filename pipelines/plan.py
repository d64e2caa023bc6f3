"""Plan the excavator's base poses over every dig area of DIR/site.tif (the global planner, paper §III-B).

Reads DIR/site.tif (bands excavation_mask, occupancy, elevation, traversable) and the
machine profile; writes DIR/plan/plan.json (versioned schema, for the execution
stack), DIR/plan/plan.geojson (QGIS), DIR/plan/plan.kml (Google Earth) and
DIR/plan/plan.png (top view), and DIR/plan/paths.json: the drivable path of every leg
between consecutive base poses (docs/navigation.md; ``--no-paths`` skips it; a leg
without a path is an error naming the pose pair unless ``--allow-partial``). When no lane pattern, start corner or orientation of
some area satisfies its constraints (collision, dug ground, dumping), nothing is
written and the message names the area, lane and constraint.

Example:

  sitemap plan --site out/sample --preset bulk
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, SiteOpt, Ui, VerboseOpt, user_errors


def _prune(kwargs: dict) -> None:
    from pipelines.provenance import prune_after_failure

    prune_after_failure(kwargs.get("site", Path("site")), "plan")


@user_errors("plan", on_error=_prune)
def command(
    site: SiteOpt,
    machine_file: Annotated[
        Optional[Path],
        typer.Option("--machine", help="Machine profile YAML (default: the config's machine: section, else the M545-like defaults).", show_default=False),
    ] = None,
    preset: Annotated[Optional[str], typer.Option("--preset", help="Cost weights of eq. 3: bulk (pits) or trench.", show_default=False)] = None,
    no_orientation_opt: Annotated[bool, typer.Option("--no-orientation-opt", help="Lanes along each area's main axis (no search over θ).")] = False,
    no_zones: Annotated[bool, typer.Option("--no-zones", help="Leave the per-pose workspace zones out of plan.geojson and plan.kml (smaller files).")] = False,
    no_paths: Annotated[bool, typer.Option("--no-paths", help="Skip the navigation paths between base poses (plan/paths.json).")] = False,
    allow_partial: Annotated[
        bool, typer.Option("--allow-partial", help="Write the plan even if some legs have no path (they are listed as unsolved in paths.json).")
    ] = False,
    allow_no_dump: Annotated[
        bool, typer.Option("--allow-no-dump", help="Warn instead of failing when a dig area has no ground to dump on within reach.")
    ] = False,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    import io
    import json
    import time

    import numpy as np

    from pipelines.site import SiteDir
    from planning.bench.metrics import path_length, path_score, workspace_score, workspace_score_digbench
    from planning.config import PlannerConfig
    from planning.coverage import PlanningInfeasible
    from planning.coverage.planner import plan_site
    from planning.io.plan_geojson import plan_to_geojson
    from planning.io.plan_json import json_safe, to_json
    from planning.io.plan_kml import plan_to_kml
    from planning.io.plan_png import render_plan
    from planning.plan import Plan
    from sitemap.config import load_model
    from sitemap.errors import SitemapError
    from sitemap.grid import SiteGrid
    from sitemap.io.atomic import write_bytes_atomic, write_text_atomic
    from sitemap.machine import MachineProfile

    ui = Ui(quiet, verbose)
    if preset is not None and preset not in ("bulk", "trench"):
        raise SitemapError(f"--preset must be bulk or trench, got '{preset}'")
    sd = SiteDir.open(site)
    site_tif = sd.require(sd.site_tif, "layers")
    grid = SiteGrid.read(site_tif)
    if "excavation_mask" not in grid:
        raise SitemapError("has no band 'excavation_mask'; run `sitemap layers` to make it", site_tif)
    if machine_file is not None:
        machine = MachineProfile.load(machine_file)
    else:
        machine = load_model(MachineProfile, config, section="machine")
    cfg = load_model(PlannerConfig, config, section="plan", preset=preset, optimize_orientation=False if no_orientation_opt else None)
    ui.debug(f"machine: {machine.name}; preset {cfg.preset}, orientation optimisation {'on' if cfg.optimize_orientation else 'off'}")

    # Soil with nowhere to go fails here, before any planning (planning/local/feasibility.py).
    from planning.local.feasibility import dump_room_problems

    dump_problems = [p.message for p in dump_room_problems(grid, machine)]
    if dump_problems and not allow_no_dump:
        raise SitemapError(
            f"no feasible plan: {dump_problems[0]}" + (f" (and {len(dump_problems) - 1} more area(s))" if len(dump_problems) > 1 else ""), site_tif
        )

    def planned(**kw) -> Plan:  # noqa: ANN003 - plan_site's θ override
        with ui.progress() as prog:
            task = prog.add_task("planning", total=None)
            try:
                plan = plan_site(grid, machine, cfg, **kw)
            except PlanningInfeasible as exc:
                if kw:
                    raise  # a re-plan at another θ: plan_checked tries the next
                raise SitemapError(f"no feasible plan: {infeasible_text(exc, grid)}", site_tif) from None
            prog.update(task, total=1, completed=1)
        return plan

    t0 = time.perf_counter()
    checker = None
    if no_paths:
        plan = planned()
    else:
        # A leg no path drives: the plan again at the next-ranked θ (docs/navigation.md).
        from pipelines.navigate import LegChecker
        from planning.coverage.leg_feedback import plan_checked

        checker = LegChecker(grid, cfg, config, ui)
        plan = plan_checked(planned, checker, checker.cfg.replan_alternatives)
    plan_time = time.perf_counter() - t0
    if not plan.base_poses:
        raise SitemapError("the planner returned no base poses", site_tif)
    plan.warnings.extend(dump_problems)
    if "elevation" in grid:  # plan_site set each pose's height from the elevation band
        missing = sum(p.height is None for p in plan.base_poses)
        if missing:
            plan.warnings.append(f"{missing} base pose(s) without a ground height (no valid elevation in site.tif)")
    else:
        plan.warnings.append("site.tif has no elevation band: poses carry no ellipsoidal height or ECEF")

    # The benchmark's scores for this plan (eqs. 10-11), next to the planner's own numbers.
    m = plan.metrics
    dig_area = float(m.dig_area_m2 or sum(a.polygon.area for a in plan.areas))
    xy = np.array([[p.x, p.y] for p in plan.base_poses])
    n = len(plan.base_poses)
    if m.plan_time_s is None:
        m.plan_time_s = plan_time
    m.pose_path_length_m = path_length(xy)
    m.S_p = path_score(m.pose_path_length_m, dig_area)
    m.S_w = workspace_score(n, dig_area, machine.r_max)
    m.S_w_digbench = workspace_score_digbench(n, dig_area, machine.r_max)

    plan.warnings[:] = name_areas_in_warnings(plan, grid)  # "area 0" -> 'area 0 ("Graben Leitung")'
    paths_text = None
    if not no_paths:
        from pipelines.navigate import plan_paths

        paths_text = plan_paths(plan, grid, cfg, config, site_tif, allow_partial, ui, checker)

    # Everything is rendered before anything is written: no partial plan directory.
    from pipelines.provenance import plan_options
    from planning.io.plan_json import validate
    from sitemap.provenance import record

    doc = json.loads(to_json(plan, validate_output=False))
    doc["provenance"] = record("plan", {"site": site_tif}, config, {"plan": cfg, "machine": machine, "options": plan_options(no_zones, no_paths)})
    validate(doc)
    texts = {
        sd.plan_json: json.dumps(doc, indent=1, allow_nan=False) + "\n",
        sd.plan_geojson: json.dumps(json_safe(plan_to_geojson(plan, zones=not no_zones)), allow_nan=False) + "\n",
        sd.plan_kml: plan_to_kml(plan, zones=not no_zones).kml(),
    }
    png = io.BytesIO()
    render_plan(plan, grid, title=f"{site_tif.parent.name}: {n} base poses, {len(plan.lanes)} lanes, {len(plan.cells)} cells").savefig(png, format="png")
    if paths_text is not None:
        texts = {sd.plan_paths: paths_text, **texts}
    for path, text in texts.items():
        write_text_atomic(path, text)
    write_bytes_atomic(sd.plan_png, png.getvalue())
    if paths_text is None:
        sd.plan_paths.unlink(missing_ok=True)  # never leave the legs of an earlier plan beside this one

    for w in plan.warnings:
        ui.info(f"[yellow]warning:[/yellow] {w}")
    cov, strict = m.coverage, m.coverage_strict
    ui.info(
        f"wrote {sd.plan_dir}/: {len(plan.areas)} area(s), {len(plan.cells)} cell(s), {len(plan.lanes)} lane(s), {n} base pose(s)"
        + (f"; coverage {cov:.3f} (strict {strict:.3f})" if cov is not None and strict is not None else "")
        + f"; S_p {m.S_p:.2f}, S_w {m.S_w:.2f}; {plan_time:.1f} s"
    )


def infeasible_text(exc, grid) -> str:  # noqa: ANN001 - PlanningInfeasible, SiteGrid
    """The planner's message with its area named by the drawn placemark(s) under it."""
    from sitemap.layers.names import area_text

    lane = f", lane {exc.lane_id}" if exc.lane_id is not None else ""
    return f"{area_text(grid, exc.area_id, getattr(exc, 'polygon', None))}{lane}: {exc.constraint} constraint: {exc.message}"


def name_areas_in_warnings(plan, grid) -> list[str]:  # noqa: ANN001 - Plan, SiteGrid
    """Warnings that start with the planner's ``area N`` also get the placemark name(s): ``area 0 ("Graben Leitung")``."""
    import re

    from sitemap.layers.names import names_under

    polygons = {a.id: a.polygon for a in plan.areas}
    out = []
    for w in plan.warnings:
        m = re.match(r"area (\d+)\b", w)
        names = names_under(grid, polygons.get(int(m.group(1)))) if m else []
        quoted = ", ".join(f'"{n}"' for n in names)
        out.append(f"area {m.group(1)} ({quoted}){w[m.end() :]}" if names else w)
    return out
