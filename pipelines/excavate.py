"""Run the plan in simulation with the local excavation planner (paper §III-D, §IV-C): where each scoop digs and where its soil goes.

Reads DIR/site.tif and DIR/plan/plan.json; at each base pose in order the state
machine digs the pose's patch (front zone first, then the lateral zones), dumps each
bucket by eqs. 6 and 8 (temporary soil may wait on dig ground a later pose digs
again; `excavate: {temporary_dump: false}` in --config forbids it), grades, and moves
neutral soil on to a permanent dump once one is in reach. Writes DIR/plan/excavation.json (every action, versioned schema),
DIR/asdug.tif (elevation, cut, fill, residual on the site grid), DIR/plan/excavation.png
and .gif (Fig. 11/12 views) and DIR/excavate_report.json. With ``--paths`` every leg
between base poses is planned again on the simulated surface after its pose (soil piles
blocked, dug ground kept off; docs/navigation.md): DIR/plan/excavation_paths.json.
Nothing is written when an input is bad.

Example:

  sitemap excavate --site out/sample --seed 7
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, SiteOpt, Ui, VerboseOpt, user_errors

GIF_MAX_SIDE = 240  # cells of the animation's longer side (decimated grid)


def check_plan_matches(plan, grid, plan_path: Path) -> None:
    """One-line error when plan.json was made on another site.tif (grid or CRS)."""
    from sitemap.errors import SitemapError

    if not plan.crs.equals(grid.crs):
        raise SitemapError(f"was planned in another CRS ({plan.crs.name}) than site.tif ({grid.crs.name}); run `sitemap plan` again", plan_path)
    if tuple(plan.grid_shape) != tuple(grid.shape) or not plan.grid_transform.almost_equals(grid.transform, precision=1e-6):
        raise SitemapError(
            f"was planned on another grid ({plan.grid_shape[0]}x{plan.grid_shape[1]} cells) than site.tif "
            f"({grid.shape[0]}x{grid.shape[1]}); run `sitemap plan` again",
            plan_path,
        )


@user_errors("excavate")
def command(
    site: SiteOpt,
    machine_file: Annotated[
        Optional[Path], typer.Option("--machine", help="Machine profile YAML (default: the one the plan was made for).", show_default=False)
    ] = None,
    until_pose: Annotated[Optional[int], typer.Option("--until-pose", help="Stop after this base pose (0-based).", show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the digging planner's sampler (recorded in the outputs).")] = 0,
    paths: Annotated[
        bool, typer.Option("--paths", help="Re-plan every leg between base poses on the simulated surface after its pose (plan/excavation_paths.json).")
    ] = False,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    import json

    import numpy as np

    from pipelines.site import SiteDir, write_report
    from planning.io.plan_json import from_json as plan_from_json
    from planning.local import LocalPlannerConfig, SiteInputs, excavate, pose_inputs
    from planning.local.io import to_dict, to_json
    from planning.local.metrics import asdug_layers, report
    from planning.local.render import render_gif, render_png
    from sitemap.config import load_model
    from sitemap.errors import SitemapError
    from sitemap.grid import SiteGrid
    from sitemap.io.atomic import write_bytes_atomic, write_text_atomic
    from sitemap.machine import MachineProfile

    ui = Ui(quiet, verbose)
    sd = SiteDir.open(site)
    site_tif = sd.require(sd.site_tif, "layers")
    plan_path = sd.require(sd.plan_json, "plan")
    grid = SiteGrid.read(site_tif)
    inputs_site = SiteInputs.from_grid(grid, site_tif)
    plan = plan_from_json(plan_path)
    check_plan_matches(plan, grid, plan_path)
    if not plan.base_poses:
        raise SitemapError("has no base poses", plan_path)
    machine = MachineProfile.load(machine_file) if machine_file is not None else plan.machine
    cfg = load_model(LocalPlannerConfig, config, section="excavate")
    if until_pose is not None and not 0 <= until_pose < len(plan.base_poses):
        raise SitemapError(f"--until-pose must be in 0..{len(plan.base_poses) - 1}, got {until_pose}")

    inputs = pose_inputs(plan, grid, machine, inputs_site.dig)
    step = max(1, int(np.ceil(max(grid.shape) / GIF_MAX_SIDE)))
    legs = None
    if paths:
        from pipelines.navigate import surface_legs

        legs = surface_legs(plan, grid, inputs_site.elevation0, machine, config)
    with ui.progress() as prog:
        task = prog.add_task("excavating", total=len(plan.base_poses) if until_pose is None else until_pose + 1)
        result = excavate(
            inputs_site,
            inputs,
            machine,
            cfg,
            seed=seed,
            until_pose=until_pose,
            progress=lambda k, n: prog.update(task, completed=k),
            frame_step=step,
            on_pose=None if legs is None else legs.after_pose,
        )
    rep = report(inputs_site, inputs, result, cfg.dig_tolerance)
    if legs is not None:
        rep["navigation"] = {"legs": len(legs.legs), "solved": sum(leg.result.solved for leg in legs.legs), "invalid_states": legs.checked.invalid}
    totals = {k: rep[k] for k in ("poses", "scoops", "cycles", "volume_cut_m3", "volume_filled_m3", "rehandled_m3", "estimated_time_s")}
    doc = to_dict(
        result, crs=grid.crs, transform=grid.transform, shape=grid.shape, plan_name="plan.json", config=json.loads(cfg.model_dump_json()), totals=totals
    )
    text = to_json(doc)
    busiest = max(range(len(result.records)), key=lambda k: result.records[k].cycles)
    png = render_png(
        inputs_site,
        result.state.elevation,
        inputs.poses[: len(result.records)],
        machine,
        busiest,
        f"{site_tif.parent.name}: {rep['scoops']} scoops, {rep['volume_cut_m3']:.1f} m3 cut, {rep['estimated_time_s'] / 3600:.2f} h",
    )
    gif = render_gif(inputs_site, result.frames, inputs.poses, step)
    asdug = grid.like(asdug_layers(inputs_site, result.state.elevation))
    asdug.tags = {"seed": str(seed)}
    paths_text = None
    if legs is not None:
        from pipelines.navigate import surface_paths_text

        paths_text = surface_paths_text(legs, grid.crs.to_wkt(), ui)
    # Everything is rendered before anything is written.
    asdug.write(sd.asdug_tif, dtype="float64")
    if paths_text is not None:
        write_text_atomic(sd.plan_dir / "excavation_paths.json", paths_text)
    write_text_atomic(sd.excavation_json, text)
    write_bytes_atomic(sd.excavation_png, png)
    write_bytes_atomic(sd.excavation_gif, gif)
    from pipelines.provenance import excavate_options
    from sitemap.provenance import record

    rep["provenance"] = record(
        "excavate", {"site": site_tif, "plan": plan_path}, config, {"excavate": cfg, "options": excavate_options(machine_file, until_pose, seed)}
    )
    write_report(sd.excavate_report, rep)
    ui.info(
        f"wrote {sd.excavation_json}, {sd.asdug_tif}: {rep['poses']} pose(s), {rep['scoops']} scoops (mean {rep['scoop_volume_mean_m3']:.2f} m3), "
        f"cut {rep['volume_cut_m3']:.1f} m3 (re-handled {rep['rehandled_m3']:.1f} m3), grade RMSE {rep['grade_rmse_m'] * 100:.1f} cm, "
        f"{rep['residual_above_tolerance_fraction']:.1%} of dig cells above target; est. {rep['estimated_time_s'] / 3600:.2f} h; {rep['compute_time_s']:.1f} s"
    )
    bad = {k: v for k, v in rep["pose_reasons"].items() if k != "complete"}
    if bad:
        ui.info(f"[yellow]warning:[/yellow] poses ended early: {bad}")
    if rep["temporary_soil_left_m3"] > 1e-3:
        ui.info(
            f"[yellow]warning:[/yellow] {rep['temporary_soil_left_m3']:.1f} m3 of temporary soil left on dig ground "
            "(the poses that were to dig it again ended early)"
        )
