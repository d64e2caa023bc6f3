"""Run every stage: register -> rasterize -> layers -> plan -> excavate, skipping stages that are up to date.

A stage is skipped when all its outputs exist and the provenance record they
were written with still matches: the content (sha256) of its inputs, the --config
file, the settings and the sitemap version. Re-running after editing or swapping
the design KML redoes layers and plan; a file only touched redoes nothing. A stage
that fails removes the outputs it leaves stale, so the site never keeps a plan made
for another design. --force redoes everything.

Example:

  sitemap run sample_scans sample_scans/design.kml --site out/sample
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, SiteOpt, Ui, VerboseOpt, user_errors
from pipelines.site import SiteDir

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


def _stages(survey: Path, design: Path, site: SiteDir, config: Path | None) -> list[tuple[str, list[str], list[Path], list[Path]]]:
    """(name, CLI args, inputs, outputs) for each stage of pipelines.stages.PIPELINE, in order."""
    from pipelines.stages import PIPELINE

    extra = [config] if config is not None else []
    args = {"survey": [str(survey)], "design": [str(design)]}
    inputs = {"survey": _survey_inputs(survey), "design": [design]}
    return [
        (
            s.name,
            [s.name] + [a for k in s.run_args for a in (args[k] if k in args else [str(site.file(k))])],
            [p for k in s.run_inputs for p in (inputs[k] if k in inputs else [site.file(k)])] + extra,
            [site.file(k) for k in s.run_outputs],
        )
        for s in PIPELINE
    ]


@user_errors("run")
def command(
    survey: Annotated[Path, typer.Argument(help="Survey directory or ROS 1/ROS 2 bag.", show_default=False)],
    design: Annotated[Path, typer.Argument(help="Design KML/KMZ/GeoJSON with the dig, dump, no-go... polygons.", show_default=False)],
    site: SiteOpt,
    force: Annotated[bool, typer.Option("--force", help="Run every stage even if its outputs are up to date.")] = False,
    until: Annotated[Optional[str], typer.Option("--until", help="Stop after this stage (register, rasterize, layers, plan, excavate).")] = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    from pipelines.cli import app
    from pipelines.provenance import stale_reasons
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
    for name, args, _inputs, _outputs in stages:
        why = [] if stale else stale_reasons(sd, name, survey, design, config)
        stale = stale or bool(why)
        if not stale:
            ui.info(f"[green]✓[/green] {name}: up to date")
        else:
            ui.info(f"[bold]▶ {name}[/bold]" + (f" ({'; '.join(why)})" if why else ""))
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
