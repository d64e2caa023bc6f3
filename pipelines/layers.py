"""Merge a design drawn in Google Earth (KML/KMZ) or QGIS (GeoJSON) onto the terrain grid.

Reads DIR/terrain.tif and the design; writes DIR/site.tif (bands elevation,
target_elevation, excavation_mask, occupancy, dig_area, dump_sdf, plus ground and
traversable when the terrain has them), DIR/layers_report.json (areas, cut volumes, dump
capacity, warnings), DIR/site.png and DIR/site_layers.kml for review.

A polygon's role is a word in its name or its folder's name: dig, dump, neutral (temp
dump), nodump, nogo, obstacle (fence). A dig target: depth=<m> or elevation=<m> (EGM96,
above sea level, for KML like Google Earth) in the name or description, or absolute
vertex altitudes for a sloped floor.

With --template, writes a starting design fitted to the site instead (DESIGN.kml if
given, else DIR/layers_template.kml).

Example: sitemap layers design.kml --site out/site --boundary-width 0.5
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, SiteOpt, Ui, VerboseOpt, user_errors

NO_ARGS_IS_HELP = True


class Datum(str, Enum):
    egm96 = "egm96"
    ellipsoidal = "ellipsoidal"


def _prune(kwargs: dict[str, Any]) -> None:
    from pipelines.provenance import prune_after_failure

    if kwargs.get("site") is not None and not kwargs.get("template"):
        prune_after_failure(kwargs["site"], "layers", design=kwargs.get("design"))


@user_errors("layers", on_error=_prune)
def command(
    site: SiteOpt,
    design: Annotated[Optional[Path], typer.Argument(help="Design: .kml, .kmz, .geojson or .json.", show_default=False)] = None,
    config: ConfigOpt = None,
    template: Annotated[bool, typer.Option("--template", help="Write an example design for the site's extent and stop.")] = False,
    boundary_width: Annotated[Optional[float], typer.Option(help="m; no-dump band outside each dig area (default 0.5).", show_default=False)] = None,
    fence_width: Annotated[Optional[float], typer.Option(help="m; width fence/obstacle lines are buffered to (default 0.3).", show_default=False)] = None,
    pile_height: Annotated[Optional[float], typer.Option(help="m; pile height for dump capacity (default 2.0).", show_default=False)] = None,
    elevation_datum: Annotated[
        Optional[Datum],
        typer.Option(help="Datum of elevation= targets and vertex altitudes (default egm96 for KML/KMZ, ellipsoidal for GeoJSON).", show_default=False),
    ] = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    from pipelines.site import SiteDir
    from sitemap.config import load_model
    from sitemap.errors import SitemapError
    from sitemap.layers.config import LayersConfig

    ui = Ui(quiet, verbose)
    cfg = load_model(
        LayersConfig,
        config,
        section="layers",
        boundary_width=boundary_width,
        fence_width=fence_width,
        pile_height=pile_height,
        elevation_datum=elevation_datum.value if elevation_datum is not None else None,
    )
    sd = SiteDir.open(site)
    if template:
        out, lay = write_template(sd, design)
        from sitemap.layers.template import AROUND_M, DIG_MIN_M

        if lay.free_m < AROUND_M + DIG_MIN_M / 2:
            ui.info(
                f"[yellow]warning:[/yellow] the largest square of drivable ground in terrain.tif is {2 * lay.free_m:.1f} m across; "
                f"the template needs {2 * AROUND_M + DIG_MIN_M:.0f} m and may not plan as written: move its areas onto open ground"
            )
        ui.info(f"wrote {out}: open it in Google Earth Pro, edit, save, then run `sitemap layers {out} --site {sd.root}`")
        return
    if design is None:
        raise SitemapError("give the design file (KML, KMZ or GeoJSON), or --template to write one")
    report = run_layers(design, sd, cfg, ui, config=config)
    t = report["totals"]
    for w in report["warnings"]:
        ui.info(f"[yellow]warning:[/yellow] {w}")
    ui.info(
        f"wrote {sd.site_tif}: {role_summary(report['roles'])}; dig {t['dig_area_m2']:.1f} m², cut {t['cut_volume_m3']:.1f} m³; "
        f"dump capacity {t['dump_fill_capacity_m3']:.1f} m³ at {t['pile_height_m']:g} m"
    )


# The order roles are counted in the summary line (the mask's order, obstacle last).
ROLE_ORDER = ("dig", "dump", "neutral", "nogo", "nodump", "obstacle")


def role_counts(features: list[dict[str, Any]]) -> dict[str, int]:
    """Placemark parts a role (polygons and fence lines), in :data:`ROLE_ORDER`; roles with none left out."""
    counts = {r: sum(f["role"] == r for f in features) for r in ROLE_ORDER}
    return {r: n for r, n in counts.items() if n}


def role_summary(counts: dict[str, int]) -> str:
    """``1 dig, 2 dump, 1 nogo, 1 nodump, 1 obstacle``: a wrong role shows at once."""
    return ", ".join(f"{n} {r}" for r, n in counts.items()) or "no areas"


def write_template(sd: Any, dest: Path | None) -> tuple[Path, Any]:
    from sitemap.errors import SitemapError
    from sitemap.grid import SiteGrid
    from sitemap.io.atomic import write_text_atomic
    from sitemap.layers.template import layout, template_kml

    terrain = SiteGrid.read(sd.require(sd.terrain_tif, "rasterize"))
    check_terrain(terrain, sd.terrain_tif)
    dest = Path(dest) if dest is not None else sd.root / "layers_template.kml"
    if dest.suffix.lower() != ".kml":
        raise SitemapError("the template is a KML file; give a path ending in .kml", dest)
    if dest.exists():
        raise SitemapError("exists; not overwriting a design (remove it or name another file)", dest)
    lay = layout(terrain)
    write_text_atomic(dest, template_kml(terrain, lay=lay))
    return dest, lay


def check_terrain(terrain: Any, path: Path) -> None:
    """Widths, areas and volumes are in metres: the grid must be projected in metres, with an elevation."""
    from sitemap.errors import SitemapError

    if "elevation" not in terrain:
        raise SitemapError("terrain has no 'elevation' band", path)
    crs = terrain.crs
    units = {a.unit_name.lower() for a in crs.axis_info[:2]}
    if not crs.is_projected or not units <= {"metre", "meter", "m"}:
        raise SitemapError(f"grid CRS {crs.name} is not projected in metres; rasterize to a UTM or other metric CRS", path)


def run_layers(design_path: Path, sd: Any, cfg: Any, ui: Ui, config: Path | None = None) -> dict[str, Any]:
    """The stage: read, resolve, merge, then write every output (nothing is written on error)."""
    import sitemap
    from pipelines.site import write_report
    from sitemap.errors import SitemapError
    from sitemap.grid import SiteGrid
    from sitemap.io.atomic import write_bytes_atomic, write_text_atomic
    from sitemap.layers.features import resolve
    from sitemap.layers.geoid import egm96
    from sitemap.layers.merge import MASK_CODE_TEXT, merge
    from sitemap.layers.palette import color_table
    from sitemap.layers.read import read_design
    from sitemap.layers.review import site_kml, site_png
    from sitemap.layers.roles import Role

    terrain = SiteGrid.read(sd.require(sd.terrain_tif, "rasterize"))
    check_terrain(terrain, sd.terrain_tif)
    # Everything a user can get wrong is checked here, before the progress bar starts.
    design = read_design(design_path)
    try:
        resolved = resolve(design, terrain, cfg, lambda: egm96(cfg.proj_data_dir))
    except SitemapError as exc:  # the library names rasterize's parameter; say the command
        raise exc.naming({"vertical_crs": "--vertical-crs"}) from None
    for f in resolved.features:
        ui.debug(f"{f.role}: {f.label}")
    with ui.progress() as p:
        task = p.add_task("layers", total=3)
        merged = merge(terrain, resolved, cfg)
        p.advance(task)
        digs = [f for f in resolved.features if f.role is Role.DIG]
        labels = []
        for d, f in zip(merged.dig, digs):
            pt = f.geometry.representative_point()
            labels.append((f"{d['cut_volume_m3']:.0f} m³", pt.x, pt.y))
        png = site_png(merged.site, labels, title=f"{design_path.name} on {sd.terrain_tif.name}")
        kml = site_kml(merged.site, merged.dig, [f.geometry for f in digs], name=f"sitemap layers: {design_path.name}")
        p.advance(task)
        report = {
            "sitemap_version": sitemap.__version__,
            "design": str(design_path),
            "format": design.format,
            "terrain": str(sd.terrain_tif),
            "grid": {"crs": terrain.crs.to_string(), "resolution_m": terrain.resolution, "shape": list(terrain.shape), "bounds": list(terrain.bounds)},
            "heights": merged.site.tags["heights"],
            "elevation_datum": resolved.datum,
            "geoid": resolved.geoid.info() if resolved.geoid is not None else None,  # type: ignore[attr-defined]
            "config": cfg.model_dump(mode="json"),
            "mask_codes": MASK_CODE_TEXT,
            "totals": merged.totals,
            "dig": merged.dig,
            "dump": merged.dump,
            "features": [{"name": f.label, "role": str(f.role), "kind": "line" if f.is_line else "polygon"} for f in resolved.features],
            "roles": role_counts([{"role": str(f.role)} for f in resolved.features]),
            "warnings": resolved.warnings + merged.warnings,
            "ignored": resolved.ignored,
            "notes": resolved.notes,
        }
        import json

        from sitemap.provenance import TIFF_TAG, record

        report["provenance"] = record("layers", {"design": design_path, "terrain": sd.terrain_tif}, config, {"layers": cfg})
        site = merged.site
        site.tags["layers_design"] = design_path.name
        site.tags["sitemap_stage"] = "layers"
        site.tags[TIFF_TAG] = json.dumps(report["provenance"], sort_keys=True)
        site.write(sd.site_tif, cog=True)
        # The mask again as one integer band with the Fig. 4 colour table: a TIFF palette
        # belongs to a one-band integer file, and site.tif's bands share one float type.
        site.like({"excavation_mask": site["excavation_mask"]}).write(sd.site_mask_tif, dtype="uint8", cog=True, colormap=color_table())
        write_bytes_atomic(sd.site_png, png)
        write_text_atomic(sd.site_layers_kml, kml)
        write_report(sd.layers_report, report)
        p.advance(task)
    return report
