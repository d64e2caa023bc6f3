"""Simulate a LiDAR + RTK-GPS survey of the known sample site (with its ground truth).

Writes a survey directory (scans/, gps.csv, survey.yaml), the sample design.kml and
truth/ (true trajectory, true antenna positions, world.json). Deterministic for a seed.
The shipped sample_scans/ is `sitemap synth sample_scans --force`.

Example: sitemap synth /tmp/survey --faults paper --format pcd --columns 1024 --sweep-period 0.5
"""

from __future__ import annotations

import os
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, Ui, VerboseOpt, user_errors
from sitemap.errors import SitemapError
from sitemap.io.atomic import atomic_dir

NO_ARGS_IS_HELP = True


class Faults(str, Enum):
    none = "none"
    paper = "paper"


class Format(str, Enum):
    pcd = "pcd"
    pcd_ascii = "pcd-ascii"
    ply = "ply"
    las = "las"
    laz = "laz"
    bin = "bin"


@user_errors("synth")
def command(
    out: Annotated[Path, typer.Argument(help="Output survey directory (must be empty or missing unless --force).")],
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the terrain and the noise.")] = None,
    faults: Annotated[
        Optional[Faults],
        typer.Option("--faults", help="GPS faults: none, or paper (15 s outage, 20 s float, 5 outliers).", show_default="none"),
    ] = None,
    fmt: Annotated[Optional[Format], typer.Option("--format", help="Scan file format.", show_default="laz")] = None,
    columns: Annotated[Optional[int], typer.Option("--columns", min=16, help="Azimuth samples per sweep.", show_default="512")] = None,
    sweep_period: Annotated[
        Optional[float], typer.Option("--sweep-period", min=0.1, help="Seconds between written sweeps (0.1 = all).", show_default="1.0")
    ] = None,
    duration: Annotated[Optional[float], typer.Option("--duration", min=1.0, help="Survey length in seconds (default: one loop).")] = None,
    timestamps: Annotated[bool, typer.Option("--timestamps", help="Also write timestamps.txt.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace a non-empty OUT.")] = False,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    from sitemap.config import load_model
    from sitemap.synth import GpsFaults, SynthConfig, build_world, make_survey

    ui = Ui(quiet, verbose)
    if out.resolve() in (Path.cwd().resolve(), *Path.cwd().resolve().parents):
        raise SitemapError("refusing to replace the current directory or one above it", out)
    if out.exists() and not out.is_dir():
        raise SitemapError("exists and is not a directory", out)
    if out.exists() and any(out.iterdir()) and not force:
        raise SitemapError("directory is not empty (use --force to replace it)", out)

    over: dict = {
        "seed": seed,
        "scan_format": fmt.value if fmt else None,
        "columns": columns,
        "sweep_period_s": sweep_period,
        "duration_s": duration,
        "timestamps_txt": timestamps or None,
    }
    if seed is not None:
        over["world"] = {"seed": seed}
    cfg = load_model(SynthConfig, config, section="synth" if config else None, **over)
    world = build_world(cfg.world)
    if faults is Faults.none:
        cfg = cfg.model_copy(update={"faults": None})
    elif faults is Faults.paper:
        from sitemap.synth.survey import survey_motion, sweep_times_rel

        d = float(sweep_times_rel(cfg, survey_motion(cfg, world))[-1])
        try:
            cfg = cfg.model_copy(update={"faults": GpsFaults.paper(d)})
        except ValueError as exc:
            raise SitemapError(f"--faults paper: {exc}", out) from exc

    # Build beside OUT, then swap it in, so OUT is never half written.
    with atomic_dir(out) as tmp:
        with ui.progress() as p:
            task = p.add_task("ray casting sweeps", total=None)
            make_survey(tmp, cfg, progress=lambda k, n: p.update(task, completed=k, total=n), world=world)
        _fix_modes(tmp)
    n = len(list((out / "scans").iterdir()))
    ui.info(f"wrote {out}: {n} sweeps ({cfg.scan_format}), gps.csv, survey.yaml, design.kml, truth/")


def _fix_modes(root: Path) -> None:
    """Temp files are created 0600; a survey is data to share, so make it world-readable."""
    os.chmod(root, 0o755)
    for d, dirs, files in os.walk(root):
        for name in dirs:
            os.chmod(Path(d) / name, 0o755)
        for name in files:
            os.chmod(Path(d) / name, 0o644)
