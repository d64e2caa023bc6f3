"""The ``sitemap`` console script: one sub-command a stage, each in its own module.

Stage modules import their heavy libraries (open3d, gtsam, rasterio...) inside the
command function so ``sitemap --help`` stays fast.
"""

from __future__ import annotations

import importlib

import typer

from pipelines.stages import STAGES

app = typer.Typer(
    name="sitemap",
    help="LiDAR survey of a construction site -> georeferenced maps -> excavation plans.\n\n"
    "Stages read and write one site directory (--site DIR):\n\n"
    "  sitemap register SURVEY --site DIR\n\n"
    "  sitemap rasterize --site DIR\n\n"
    "  sitemap layers DESIGN.kml --site DIR\n\n"
    "  sitemap plan --site DIR",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


def reflow(doc: str | None) -> str | None:
    """A module docstring as help text: the lines of each paragraph joined, so rich wraps
    them to the terminal (it keeps single newlines, which at 80 columns leaves lines of
    one or two words); indented paragraphs (examples) are kept line by line."""
    if not doc:
        return doc
    paragraphs = []
    for para in doc.strip().split("\n\n"):
        lines = para.splitlines()
        paragraphs.append(para if any(ln.startswith(" ") for ln in lines) else " ".join(ln.strip() for ln in lines))
    return "\n\n".join(paragraphs)


# One sub-command a stage of pipelines.stages, in pipeline order. A module that is
# not there yet is skipped, so the CLI always starts.
for _stage in STAGES:
    _name, _module = _stage.name, _stage.module
    try:
        _mod = importlib.import_module(_module)
    except ModuleNotFoundError as _exc:
        if _exc.name != _module:
            raise
        continue
    app.command(name=_name, help=reflow(_mod.__doc__), no_args_is_help=getattr(_mod, "NO_ARGS_IS_HELP", False))(_mod.command)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
