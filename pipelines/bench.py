"""Benchmark the global planner on building footprints (the paper's §V-A datasets).

Builds one of the five datasets from a GeoJSON of WGS84 building polygons (any
source; only the geometry is used; each site is projected to its UTM zone), plans
every site with the full planner or the zig-zag baseline, in parallel with dask
(a LocalCluster, or the cluster of --scheduler tcp://HOST:PORT), and prints success rate, S_p, S_w (paper and digbench forms), coverage (paper and
strict) and planning time as mean (std) over the successful sites.

Example:

  sitemap bench data/benchmarks/zurich_foundations_dev.geojson \\
      --dataset foundations --limit 20 --out foundations.json
"""

from __future__ import annotations

import os
from contextlib import nullcontext
from pathlib import Path
from typing import Annotated, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, Ui, VerboseOpt, user_errors

NO_ARGS_IS_HELP = True


@user_errors("bench")
def command(
    footprints: Annotated[Path, typer.Argument(help="GeoJSON of building footprints (WGS84 polygons, or a legacy crs member).", show_default=False)],
    dataset: Annotated[
        str, typer.Option("--dataset", metavar="NAME", help="foundations | exterior | exterior-traversable | crops | exterior-crops.", show_default=False)
    ],
    crops: Annotated[
        Optional[Path], typer.Option("--crops", help="GeoJSON of crop windows (WGS84 polygons); needed by the crop datasets.", show_default=False)
    ] = None,
    planner: Annotated[str, typer.Option("--planner", help="full (the paper's planner) or zigzag (the fixed-axis baseline).")] = "full",
    no_orientation_opt: Annotated[bool, typer.Option("--no-orientation-opt", help="Lanes along each area's main axis (no search over θ).")] = False,
    preset: Annotated[Optional[str], typer.Option("--preset", help="Cost weights of eq. 3: bulk or trench.", show_default=False)] = None,
    machine_file: Annotated[Optional[Path], typer.Option("--machine", help="Machine profile YAML.", show_default=False)] = None,
    limit: Annotated[Optional[int], typer.Option("--limit", min=1, metavar="N", help="Only the first N sites (file order).", show_default=False)] = None,
    workers: Annotated[
        Optional[int], typer.Option("--workers", min=1, metavar="N", help="Parallel worker processes (default: all cores).", show_default=False)
    ] = None,
    scheduler: Annotated[
        Optional[str],
        typer.Option("--scheduler", metavar="ADDRESS", help="A running dask.distributed scheduler (tcp://HOST:PORT) to plan on.", show_default=False),
    ] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write the results as JSON (format: docs/plan_files.md).", show_default=False)] = None,
    csv: Annotated[Optional[Path], typer.Option("--csv", help="Write one row a site as CSV.", show_default=False)] = None,
    compare: Annotated[
        bool,
        typer.Option(
            "--compare/--no-compare", help="With the full planner, also run it with the other orientation setting and the zig-zag baseline, side by side."
        ),
    ] = True,
    paths: Annotated[
        bool,
        typer.Option(
            "--paths",
            help="Also plan every leg between the full planner's poses (navigation, RRT* over Reeds–Shepp) and re-check it; the results gain `navigation`.",
        ),
    ] = False,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    from rich.console import Console

    from pipelines.common import console
    from pipelines.site import write_report
    from planning.bench.datasets import DATASETS, attribution, build_sites, read_footprints
    from planning.bench.runner import PLANNERS, BenchConfig, RunSpec, csv_text, local_cluster, results_table, run_sites, summarize
    from planning.io.plan_json import json_safe
    from sitemap.config import load_model
    from sitemap.errors import SitemapError
    from sitemap.io.atomic import write_text_atomic
    from sitemap.machine import MachineProfile

    ui = Ui(quiet, verbose)
    if dataset not in DATASETS:
        raise SitemapError(f"--dataset must be one of {', '.join(DATASETS)}, got '{dataset}'")
    if planner not in PLANNERS:
        raise SitemapError(f"--planner must be one of {', '.join(PLANNERS)}, got '{planner}'")
    if preset is not None and preset not in ("bulk", "trench"):
        raise SitemapError(f"--preset must be bulk or trench, got '{preset}'")
    machine = MachineProfile.load(machine_file)
    planner_cfg = None
    if planner == "full":
        from planning.config import PlannerConfig

        planner_cfg = load_model(PlannerConfig, config, section="plan", preset=preset, optimize_orientation=False if no_orientation_opt else None)
    bench_cfg = load_model(BenchConfig, config, section="bench")
    fp = read_footprints(footprints)
    windows = read_footprints(crops) if crops is not None else None
    sites = build_sites(dataset, fp, windows, bench_cfg.datasets, limit)
    if not sites:
        raise SitemapError(f"no {dataset} sites with a dig area", footprints)
    note = attribution(fp, windows)
    nav_cfg = None
    if paths:
        from planning.navigation import NavigationConfig

        nav_cfg = load_model(NavigationConfig, config, section="navigation")
    spec = RunSpec(planner=planner, machine=machine, planner_config=planner_cfg, metrics=bench_cfg.metrics, paths=paths, navigation=nav_cfg)
    # Every table shows the full planner beside what it adds to: θ = φ and the zig-zag.
    specs = [spec]
    if compare and planner == "full":
        specs.append(RunSpec("full", machine, planner_cfg.model_copy(update={"optimize_orientation": not planner_cfg.optimize_orientation}), bench_cfg.metrics))
        specs.append(RunSpec("zigzag", machine, None, bench_cfg.metrics))
    n_workers = workers or os.cpu_count() or 1
    ui.info(f"{dataset}: {len(sites)} site(s), {len(specs)} run(s), " + (f"scheduler {scheduler}" if scheduler else f"{n_workers} worker(s)"))

    def label(sp: RunSpec) -> str:
        return sp.planner if sp.planner != "full" else ("full" if sp.orientation_optimization else "full, θ = φ")

    summaries = []
    if scheduler is not None:
        from sitemap.cluster import connect

        cluster = connect(scheduler)
    else:
        cluster = local_cluster(min(n_workers, len(sites))) if n_workers > 1 and len(sites) > 1 else nullcontext()
    with ui.progress() as prog, cluster as client:
        for sp in specs:
            task = prog.add_task(f"{dataset} ({label(sp)})", total=len(sites))
            results = run_sites(sites, sp, n_workers, on_done=lambda r, t=task: prog.advance(t), client=client)
            summaries.append(summarize(results, dataset, sp, note, str(footprints)))
    for sm in summaries:
        for r in sm["per_site"]:
            if r.get("traceback"):
                ui.debug(f"site {r['id']} ({sm['planner']}): {r['traceback']}")
            elif r.get("error") and verbose:
                ui.debug(f"site {r['id']} ({sm['planner']}): {r['error']}")
    # Rows in the order of the paper's ablation: full, full with θ = φ, zig-zag.
    summaries.sort(key=lambda sm: (sm["planner"] != "full", not sm["orientation_optimization"]))
    primary = next(sm for sm in summaries if sm["planner"] == spec.planner and sm["orientation_optimization"] == spec.orientation_optimization)
    others = [sm for sm in summaries if sm is not primary]
    summary = {**primary, "compared_with": others} if others else primary
    if not quiet:
        # Piped or captured output gets the whole table, not an 80-column squeeze.
        out_console = console if console.is_terminal else Console(stderr=True, highlight=False, width=160)
        out_console.print(results_table(summaries, title=f"sitemap bench: {footprints.name} (mean (std) over successful sites)"))
        if note:
            out_console.print(f"[dim]{note}[/dim]")
    if out is not None:
        write_report(out, json_safe(summary))
        ui.info(f"results: {out}")
    if csv is not None:
        write_text_atomic(csv, csv_text(summaries))
        ui.info(f"per-site CSV: {csv}")
