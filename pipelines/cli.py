"""The ``sitemap`` console script: one sub-command a stage, each in its own module.

Stage modules import their heavy libraries (open3d, gtsam, rasterio...) inside the
command function so ``sitemap --help`` stays fast.
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="sitemap",
    help="LiDAR survey of a construction site -> georeferenced maps -> excavation plans.\n\n"
    "Stages read and write one site directory (--site DIR):\n\n"
    "  sitemap register SURVEY --site DIR\n\n"
    "  sitemap rasterize --site DIR\n\n"
    "  sitemap layers DESIGN.kml --site DIR\n\n"
    "  sitemap plan --site DIR\n\n"
    "  sitemap excavate --site DIR",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)

# (command name, module in pipelines/) in pipeline order. A module that is not there
# yet is skipped, so the CLI always starts.
STAGES: list[tuple[str, str]] = [
    ("synth", "pipelines.synth"),
    ("register", "pipelines.register"),
    ("rasterize", "pipelines.rasterize"),
    ("layers", "pipelines.layers"),
    ("plan", "pipelines.plan"),
    ("excavate", "pipelines.excavate"),
    ("run", "pipelines.run"),
    ("bench", "pipelines.bench"),
]

for _name, _module in STAGES:
    try:
        _mod = importlib.import_module(_module)
    except ModuleNotFoundError as _exc:
        if _exc.name != _module:
            raise
        continue
    app.command(name=_name, help=_mod.__doc__, no_args_is_help=getattr(_mod, "NO_ARGS_IS_HELP", False))(_mod.command)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
