"""The one registry of the commands and pipeline stages: their order, their module,
the site-directory files each writes, and what ``sitemap run`` passes and checks.

``pipelines.cli`` registers a sub-command per entry, ``pipelines.site.SiteDir`` has
a path attribute per file, and ``pipelines.run`` runs the entries with ``in_run``
in this order; adding a stage here is the only edit those three need.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Stage:
    name: str  # the sub-command
    module: str  # in pipelines/, with ``command`` (and optionally ``NO_ARGS_IS_HELP``)
    files: dict[str, str] = field(default_factory=dict)  # SiteDir attribute -> path inside the site directory
    in_run: bool = False  # a step of ``sitemap run``
    # For ``sitemap run``: its arguments before the common options, the files whose
    # change makes it stale, and the outputs that must be newer than them. Names are
    # SiteDir attributes, or ``survey`` / ``design`` (the arguments of ``run``).
    run_args: tuple[str, ...] = ()
    run_inputs: tuple[str, ...] = ()
    run_outputs: tuple[str, ...] = ()
    # Provenance (pipelines.provenance): the file holding the stage's record, and the
    # record's input keys -> SiteDir attribute, or ``survey`` / ``design``.
    record: str = ""
    record_inputs: tuple[tuple[str, str], ...] = ()

    @property
    def outputs(self) -> tuple[str, ...]:
        """SiteDir attributes of the files the stage writes (directories left out)."""
        return tuple(k for k, rel in self.files.items() if "." in rel.rsplit("/", 1)[-1])


STAGES: tuple[Stage, ...] = (
    Stage("synth", "pipelines.synth"),
    Stage(
        "register",
        "pipelines.register",
        {"map_laz": "map.laz", "trajectory_csv": "trajectory.csv", "register_report": "register_report.json"},
        in_run=True,
        run_args=("survey",),
        run_inputs=("survey",),
        run_outputs=("map_laz", "trajectory_csv"),
        record="register_report",
        record_inputs=(("survey", "survey"),),
    ),
    Stage(
        "rasterize",
        "pipelines.rasterize",
        {"terrain_tif": "terrain.tif", "terrain_png": "terrain.png", "rasterize_report": "rasterize_report.json"},
        in_run=True,
        run_args=("map_laz",),
        run_inputs=("map_laz",),
        run_outputs=("terrain_tif",),
        record="rasterize_report",
        record_inputs=(("map", "map_laz"),),
    ),
    Stage(
        "layers",
        "pipelines.layers",
        {
            "site_tif": "site.tif",
            "site_mask_tif": "site_mask.tif",
            "site_png": "site.png",
            "site_layers_kml": "site_layers.kml",
            "layers_report": "layers_report.json",
        },
        in_run=True,
        run_args=("design",),
        run_inputs=("design", "terrain_tif"),
        run_outputs=("site_tif",),
        record="layers_report",
        record_inputs=(("design", "design"), ("terrain", "terrain_tif")),
    ),
    Stage(
        "plan",
        "pipelines.plan",
        {
            "plan_dir": "plan",
            "plan_json": "plan/plan.json",
            "plan_geojson": "plan/plan.geojson",
            "plan_kml": "plan/plan.kml",
            "plan_png": "plan/plan.png",
            "plan_paths": "plan/paths.json",
        },
        in_run=True,
        run_inputs=("site_tif",),
        run_outputs=("plan_json",),
        record="plan_json",
        record_inputs=(("site", "site_tif"),),
    ),
    Stage(
        "excavate",
        "pipelines.excavate",
        {
            "asdug_tif": "asdug.tif",
            "excavation_json": "plan/excavation.json",
            "excavation_png": "plan/excavation.png",
            "excavation_gif": "plan/excavation.gif",
            "excavate_report": "excavate_report.json",
        },
        in_run=True,
        run_inputs=("site_tif", "plan_json"),
        run_outputs=("asdug_tif", "excavation_json"),
        record="excavate_report",
        record_inputs=(("site", "site_tif"), ("plan", "plan_json")),
    ),
    Stage("run", "pipelines.run"),
    Stage("bench", "pipelines.bench"),
    Stage("plan-batch", "pipelines.batch"),
    Stage("stamp", "pipelines.stamp"),
)

PIPELINE: tuple[Stage, ...] = tuple(s for s in STAGES if s.in_run)

# SiteDir attribute -> (path in the site directory, the stage that writes it)
SITE_FILES: dict[str, tuple[str, str]] = {attr: (rel, s.name) for s in STAGES for attr, rel in s.files.items()}
