"""Register a LiDAR + GPS survey into one georeferenced map (ECEF).

Reads SURVEY: a survey directory (scans/, gps.csv) or a ROS 1 / ROS 2 bag.
KISS-ICP odometry, then a GTSAM factor graph with GPS at the antenna
(robust loss, outlier rejection) and loop closures, then the deskewed
sweeps merged into one voxel-downsampled cloud.

Writes DIR/map.laz (LAS 1.4, EPSG:4978, mm), DIR/trajectory.csv (sensor
pose a sweep, ECEF) and DIR/register_report.json. Settings: the
register: and survey: sections of --config, then the options below.

Example: sitemap register sample_scans --site out/sample --voxel 0.05
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, SiteOpt, Ui, VerboseOpt, user_errors

NO_ARGS_IS_HELP = True


def parse_lever_arm(text: str) -> tuple[float, float, float]:
    """``"x,y,z"`` (metres) -> a 3-tuple; SitemapError otherwise."""
    import math

    from sitemap.errors import SitemapError

    parts = [p.strip() for p in text.split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise SitemapError(f"--lever-arm must be three numbers 'x,y,z' in metres, got '{text}'")
    return vals  # type: ignore[return-value]


def survey_config(base: Any, config: Path | None, **overrides: Any) -> Any:
    """The survey's own settings (survey.yaml) < the ``survey:`` section of --config < CLI options."""
    from sitemap.config import load_model, read_yaml
    from sitemap.errors import SitemapError
    from sitemap.io.survey import SurveyConfig

    data = base.model_dump()
    if config is not None:
        section = read_yaml(config).get("survey") or {}
        if not isinstance(section, dict):
            raise SitemapError("section 'survey' must be a mapping", config)
        data.update(section)
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return load_model(SurveyConfig, **data)
    except SitemapError as exc:
        raise SitemapError(exc.problem, config) from None


def _prune(kwargs: dict[str, Any]) -> None:
    from pipelines.provenance import prune_after_failure

    prune_after_failure(kwargs.get("site", Path(".")), "register", survey=kwargs.get("survey"))


@user_errors("register", on_error=_prune)
def command(
    survey: Annotated[Path, typer.Argument(help="Survey directory (scans/, gps.csv) or ROS 1 .bag / ROS 2 bag.", show_default=False)],
    site: SiteOpt,
    voxel: Annotated[Optional[float], typer.Option("--voxel", help="Map voxel size in metres (default 0.05).", show_default=False)] = None,
    lever_arm: Annotated[
        Optional[str], typer.Option("--lever-arm", help="GPS antenna in the LiDAR frame, 'x,y,z' metres (overrides survey.yaml).", show_default=False)
    ] = None,
    time_offset: Annotated[
        Optional[float], typer.Option("--time-offset", help="t_lidar = t_gps + OFFSET seconds (overrides survey.yaml).", show_default=False)
    ] = None,
    cloud_topic: Annotated[Optional[str], typer.Option("--cloud-topic", help="PointCloud2 topic of a bag (default: auto).", show_default=False)] = None,
    gps_topic: Annotated[Optional[str], typer.Option("--gps-topic", help="NavSatFix topic of a bag (default: auto).", show_default=False)] = None,
    no_robust: Annotated[bool, typer.Option("--no-robust", help="Plain least squares on GPS (no Huber loss); for comparison.")] = False,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    import time

    from pipelines.site import SiteDir, write_report
    from sitemap.config import load_model
    from sitemap.errors import SitemapError
    from sitemap.io import open_survey
    from sitemap.io.map_laz import write_map_laz
    from sitemap.io.trajectory_csv import write_trajectory_csv
    from sitemap.registration.config import RegisterConfig
    from sitemap.registration.pipeline import register

    t_start = time.perf_counter()
    ui = Ui(quiet, verbose)
    if voxel is not None and not voxel > 0:
        raise SitemapError(f"--voxel must be > 0 (metres), got {voxel}")
    arm = parse_lever_arm(lever_arm) if lever_arm is not None else None
    cfg = load_model(RegisterConfig, config, section="register")
    updates: dict[str, Any] = {}
    if voxel is not None:
        updates["mapping"] = cfg.mapping.model_copy(update={"voxel_m": voxel})
    if no_robust:
        updates["graph"] = cfg.graph.model_copy(update={"robust": "none"})
    cfg = cfg.model_copy(update=updates)
    sd = SiteDir.open(site)

    try:
        srv = open_survey(survey, cloud_topic=cloud_topic, gps_topic=gps_topic)
    except SitemapError as exc:  # the library names its parameters; say the options
        raise exc.naming({"cloud_topic": "--cloud-topic", "gps_topic": "--gps-topic"}) from None
    srv.config = survey_config(srv.config, config, lever_arm=arm, time_offset_s=time_offset)
    ui.debug(f"{srv!r}; survey config {srv.config.model_dump()}")

    with ui.progress() as bar:
        tasks: dict[str, Any] = {}

        def progress(task: str, done: int, total: int) -> None:
            if task not in tasks:
                tasks[task] = bar.add_task(task, total=total)
            bar.update(tasks[task], completed=done, total=total)

        try:
            result = register(srv, cfg, progress=progress)
        except SitemapError:
            for t in list(bar.task_ids):  # the error is the whole message, not a half bar
                bar.remove_task(t)
            raise

    t_write = time.perf_counter()
    write_trajectory_csv(sd.trajectory_csv, result.trajectory)
    write_map_laz(sd.map_laz, result.map_ecef, crs="EPSG:4978", gps_time=result.map_gps_time, intensity=result.map_intensity)
    report = result.report
    report["timings_s"]["write"] = round(time.perf_counter() - t_write, 3)
    report["timings_s"]["command"] = round(time.perf_counter() - t_start, 3)
    report["outputs"] = {"map": str(sd.map_laz), "trajectory": str(sd.trajectory_csv)}
    from pipelines.provenance import register_options
    from sitemap.provenance import record

    options = register_options(lever_arm=arm, time_offset=time_offset, cloud_topic=cloud_topic, gps_topic=gps_topic)
    report["provenance"] = record("register", {"survey": survey}, config, {"register": cfg, "options": options})
    write_report(sd.register_report, report)

    g, lp, sw = report["gps"], report["loops"], report["sweeps"]
    ui.info(
        f"registered {sw['used']} of {sw['total']} sweeps ({sw['dropped']} dropped); "
        f"GPS {g['used']} fixes used, {g['rejected_outliers']['count']} rejected as outliers, "
        f"{len(g['outages_bridged'])} outage(s) bridged; {lp['accepted']} loop closure(s); "
        f"{report['map']['points']} map points -> {sd.map_laz}"
    )
