"""Plan the excavator's base poses over every dig area of DIR/site.tif (the global planner, paper §III-B).

Reads DIR/site.tif (bands excavation_mask, occupancy, elevation, traversable) and the
machine profile; writes DIR/plan/plan.json (versioned schema, for the execution
stack), DIR/plan/plan.geojson (QGIS), DIR/plan/plan.kml (Google Earth) and
DIR/plan/plan.png (top view). When no lane pattern, start corner or orientation of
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


@user_errors("plan")
def command(
    site: SiteOpt = Path("site"),
    machine_file: Annotated[Optional[Path], typer.Option("--machine", help="Machine profile YAML (default: the config's machine: section, else the M545-like defaults).", show_default=False)] = None,
    preset: Annotated[Optional[str], typer.Option("--preset", help="Cost weights of eq. 3: bulk (pits) or trench.", show_default=False)] = None,
    no_orientation_opt: Annotated[bool, typer.Option("--no-orientation-opt", help="Lanes along each area's main axis (no search over θ).")] = False,
    no_zones: Annotated[bool, typer.Option("--no-zones", help="Leave the per-pose workspace zones out of plan.geojson and plan.kml (smaller files).")] = False,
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
    from planning.io.plan_json import json_safe, sample_heights, to_json
    from planning.io.plan_kml import plan_to_kml
    from planning.io.plan_png import render_plan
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

    t0 = time.perf_counter()
    with ui.progress() as prog:
        task = prog.add_task("planning", total=None)
        try:
            plan = plan_site(grid, machine, cfg)
        except PlanningInfeasible as exc:
            raise SitemapError(f"no feasible plan: {exc}", site_tif) from None
        prog.update(task, total=1, completed=1)
    plan_time = time.perf_counter() - t0
    if not plan.base_poses:
        raise SitemapError("the planner returned no base poses", site_tif)
    if "elevation" in grid:
        sample_heights(plan, grid["elevation"], grid.transform)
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

    # Everything is rendered before anything is written: no partial plan directory.
    texts = {
        sd.plan_json: to_json(plan),
        sd.plan_geojson: json.dumps(json_safe(plan_to_geojson(plan, zones=not no_zones)), allow_nan=False) + "\n",
        sd.plan_kml: plan_to_kml(plan, zones=not no_zones).kml(),
    }
    png = io.BytesIO()
    render_plan(plan, grid, title=f"{site_tif.parent.name}: {n} base poses, {len(plan.lanes)} lanes, {len(plan.cells)} cells").savefig(png, format="png")
    for path, text in texts.items():
        write_text_atomic(path, text)
    write_bytes_atomic(sd.plan_png, png.getvalue())

    for w in plan.warnings:
        ui.info(f"[yellow]warning:[/yellow] {w}")
    cov, strict = m.coverage, m.coverage_strict
    ui.info(
        f"wrote {sd.plan_dir}/: {len(plan.areas)} area(s), {len(plan.cells)} cell(s), {len(plan.lanes)} lane(s), {n} base pose(s)"
        + (f"; coverage {cov:.3f} (strict {strict:.3f})" if cov is not None and strict is not None else "")
        + f"; S_p {m.S_p:.2f}, S_w {m.S_w:.2f}; {plan_time:.1f} s"
    )
