"""Run every stage: register -> rasterize -> layers -> plan -> excavate, skipping stages that are up to date.

A stage is skipped when all its outputs exist and are newer than its inputs (the
rule Make uses), so re-running after editing the design KML only redoes layers and
plan. --force redoes everything.

Example:

  sitemap run sample_scans sample_scans/design.kml --site out/sample
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, SiteOpt, Ui, VerboseOpt, user_errors

NO_ARGS_IS_HELP = True


def _survey_inputs(survey: Path) -> list[Path]:
    """Files whose change makes the map stale: the bag, or the survey directory's files."""
    if survey.is_dir():
        files = [p for p in (survey / "gps.csv", survey / "survey.yaml", survey / "timestamps.txt") if p.exists()]
        scans = survey / "scans"
        if scans.is_dir():
            files.append(scans)  # a directory's mtime changes when scans are added or removed
        return files or [survey]
    return [survey]


def _stages(survey: Path, design: Path, site, config: Path | None) -> list[tuple[str, list[str], list[Path], list[Path]]]:
    """(name, CLI args, inputs, outputs) for each stage, in pipeline order."""
    extra = [config] if config is not None else []
    return [
        ("register", ["register", str(survey)], _survey_inputs(survey) + extra, [site.map_laz, site.trajectory_csv]),
        ("rasterize", ["rasterize", str(site.map_laz)], [site.map_laz] + extra, [site.terrain_tif]),
        ("layers", ["layers", str(design)], [design, site.terrain_tif] + extra, [site.site_tif]),
        ("plan", ["plan"], [site.site_tif] + extra, [site.plan_json]),
        ("excavate", ["excavate"], [site.site_tif, site.plan_json] + extra, [site.asdug_tif, site.excavation_json]),
    ]


@user_errors("run")
def command(
    survey: Annotated[Path, typer.Argument(help="Survey directory or ROS 1/ROS 2 bag.", show_default=False)],
    design: Annotated[Path, typer.Argument(help="Design KML/KMZ/GeoJSON with the dig, dump, no-go... polygons.", show_default=False)],
    site: SiteOpt = Path("site"),
    force: Annotated[bool, typer.Option("--force", help="Run every stage even if its outputs are up to date.")] = False,
    until: Annotated[Optional[str], typer.Option("--until", help="Stop after this stage (register, rasterize, layers, plan, excavate).")] = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    from pipelines.cli import app
    from pipelines.site import SiteDir, up_to_date
    from sitemap.errors import SitemapError

    ui = Ui(quiet, verbose)
    if not survey.exists():
        raise SitemapError("survey not found", survey)
    if not design.exists():
        raise SitemapError("design file not found", design)
    sd = SiteDir.open(site)
    stages = _stages(survey, design, sd, config)
    names = [s[0] for s in stages]
    if until is not None and until not in names:
        raise SitemapError(f"--until must be one of {', '.join(names)}, got '{until}'")
    common = ["--site", str(site)] + (["--config", str(config)] if config else []) + (["--quiet"] if quiet else []) + (["--verbose"] if verbose else [])
    stale = force
    for name, args, inputs, outputs in stages:
        stale = stale or not up_to_date(outputs, inputs)
        if not stale:
            ui.info(f"[green]✓[/green] {name}: up to date")
        else:
            ui.info(f"[bold]▶ {name}[/bold]")
            try:
                rc = app(args + common, standalone_mode=False)
            except SystemExit as exc:
                rc = exc.code
            except Exception as exc:  # click usage errors carry an exit code
                if getattr(exc, "exit_code", None) is None:
                    raise
                raise SitemapError(f"stage {name}: {exc}") from None
            if rc:
                raise typer.Exit(int(rc))
        if name == until:
            break
    ui.info(f"site ready: {site}")
