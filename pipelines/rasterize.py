"""Grid the registered map into terrain bands (elevation, ground, slope, step,
roughness, traversable...) as a GeoTIFF, with a picture and a report.

Reads MAP (default DIR/map.laz, or any LAS/LAZ with a CRS), writes DIR/terrain.tif,
DIR/terrain.png and DIR/rasterize_report.json. The grid is in metres: the file's own
CRS if it is projected in metres, else the UTM zone of the site (--crs auto; --crs utm
always), or --crs. Heights become WGS84 ellipsoidal metres where the file (or
--vertical-crs) gives their datum; feet are converted. --resolution is metres on the
ground, or auto (about 3 points a cell).

Example: sitemap rasterize --site site/ --resolution 0.1 --workers 2
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, SiteOpt, Ui, VerboseOpt, user_errors

# The library's parameter (as SitemapError.param names it) -> the option that sets it.
OPTIONS = {"bounds": "--bounds", "scheduler": "--scheduler", "crs": "--crs", "vertical_crs": "--vertical-crs", "resolution": "--resolution"}


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (a job scheduler, ``kill``) unwinds like Ctrl-C: the spill folder is removed
    by rasterize's own clean-up and the command exits 130 with one line."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def parse_bounds(text: str) -> tuple[float, float, float, float]:
    """``--bounds 'xmin,ymin,xmax,ymax'`` as four floats."""
    from sitemap.errors import SitemapError

    try:
        vals = tuple(float(v) for v in text.replace(",", " ").split())
    except ValueError:
        vals = ()
    if len(vals) != 4:
        raise SitemapError(f"--bounds: expected 'xmin,ymin,xmax,ymax', got '{text}'")
    return vals  # type: ignore[return-value]


def _prune(kwargs: dict) -> None:
    from pipelines.provenance import prune_after_failure

    prune_after_failure(kwargs.get("site", Path(".")), "rasterize")


@user_errors("rasterize", on_error=_prune)
def command(
    site: SiteOpt,
    map_file: Annotated[Optional[Path], typer.Argument(metavar="MAP.laz", help="LAS/LAZ to grid (default: DIR/map.laz).", show_default=False)] = None,
    resolution: Annotated[
        Optional[str], typer.Option("--resolution", "-r", help="Cell size in metres on the ground, or auto \\[default: 0.1].", show_default=False)
    ] = None,
    crs: Annotated[
        Optional[str], typer.Option("--crs", help="Grid CRS in metres: auto, utm, EPSG:xxxx or WKT; also the CRS of a file that has none.", show_default=False)
    ] = None,
    vertical_crs: Annotated[
        Optional[str],
        typer.Option("--vertical-crs", help="Datum of the file's heights if it does not say: EPSG:xxxx (e.g. 5773, EGM96) or ellipsoidal.", show_default=False),
    ] = None,
    bounds: Annotated[Optional[str], typer.Option("--bounds", help="Crop to 'xmin,ymin,xmax,ymax' in the grid CRS.", show_default=False)] = None,
    machine: Annotated[Optional[Path], typer.Option("--machine", help="Machine profile YAML (traversability limits).", show_default=False)] = None,
    workers: Annotated[
        Optional[int], typer.Option("--workers", "-j", help="Local workers: reading processes and tile threads \\[default: CPU count].", show_default=False)
    ] = None,
    scheduler: Annotated[
        Optional[str], typer.Option("--scheduler", help="dask.distributed scheduler address (workers must see --tmp-dir).", show_default=False)
    ] = None,
    chunk_size: Annotated[Optional[int], typer.Option("--chunk-size", help="Points decoded at a time \\[default: 250000].", show_default=False)] = None,
    tmp_dir: Annotated[Optional[Path], typer.Option("--tmp-dir", help="Where tiles spill to disk \\[default: inside DIR].", show_default=False)] = None,
    cog: Annotated[bool, typer.Option("--cog/--no-cog", help="Cloud-Optimized GeoTIFF (--no-cog: plain tiled GeoTIFF).")] = True,
    exact_transform: Annotated[
        bool, typer.Option("--exact-transform", help="Reproject every point with pyproj (default: control points interpolated, checked to 0.1 mm).")
    ] = False,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    import os
    import time
    from concurrent.futures import ThreadPoolExecutor

    from pipelines.site import SiteDir, write_report
    from sitemap.config import load_model
    from sitemap.errors import SitemapError
    from sitemap.machine import MachineProfile
    from sitemap.raster.config import RasterConfig
    from sitemap.raster.rasterize import BANDS, rasterize
    from sitemap.raster.render import render_terrain

    ui = Ui(quiet, verbose)
    # laspy logs a decoding failure before raising it; the error line says it once.
    logging.getLogger("laspy").setLevel(logging.CRITICAL)
    res_value: float | str | None = None
    if resolution is not None:
        if resolution.strip().lower() == "auto":
            res_value = "auto"
        else:
            try:
                res_value = float(resolution)
            except ValueError:
                raise SitemapError(f"--resolution must be a number of metres or auto, got '{resolution}'") from None
            if not res_value > 0:
                raise SitemapError(f"--resolution must be > 0 (metres), got {resolution}")
    if workers is not None and workers < 1:
        raise SitemapError(f"--workers must be >= 1, got {workers}")
    if chunk_size is not None and chunk_size < 1:
        raise SitemapError(f"--chunk-size must be >= 1, got {chunk_size}")
    cfg = load_model(
        RasterConfig,
        config,
        section="rasterize",
        resolution=res_value,
        crs=crs,
        vertical_crs=vertical_crs,
        chunk_points=chunk_size,
        transform_tolerance=0.0 if exact_transform else None,
    )
    profile = MachineProfile.load(machine)
    box = parse_bounds(bounds) if bounds is not None else None
    sd = SiteDir.open(site)
    src = Path(map_file) if map_file is not None else sd.require(sd.map_laz, "register")
    if not src.exists():
        raise SitemapError("file not found", src)
    for out in (sd.terrain_tif, sd.terrain_png, sd.rasterize_report):
        if out.exists() and out.is_dir():
            raise SitemapError("output path is a directory", out)
    if not os.access(sd.root, os.W_OK):
        raise SitemapError("site directory is not writable", sd.root)
    n_workers = workers or os.cpu_count() or 1

    t0 = time.perf_counter()
    with ui.progress() as bar:
        tasks: dict[str, int] = {}

        def progress(label: str, done: int, total: int) -> None:
            if label not in tasks:
                tasks[label] = bar.add_task({"read": "read points", "cells": "cell statistics", "bands": "terrain bands"}.get(label, label), total=total)
            bar.update(tasks[label], completed=done, total=total)

        try:
            with _sigterm_as_interrupt():
                result = rasterize(src, cfg, profile, bounds=box, workers=n_workers, scheduler=scheduler, tmp_dir=tmp_dir or sd.root, progress=progress)
        except SitemapError as exc:  # the library names its parameters; say which option sets them
            raise exc.naming(OPTIONS) from None
    grid, report = result.grid, result.report
    import json

    from pipelines.provenance import rasterize_options
    from sitemap.provenance import TIFF_TAG, record

    report["provenance"] = record("rasterize", {"map": src}, config, {"rasterize": cfg, "machine": profile, "options": rasterize_options(bounds=box, cog=cog)})
    grid.tags[TIFF_TAG] = json.dumps(report["provenance"], sort_keys=True)
    t1, c1 = time.perf_counter(), time.process_time()
    units = report["crs"]["units"]
    # The picture is drawn while GDAL writes the GeoTIFF (both release the GIL).
    with ThreadPoolExecutor(1) as pool:
        png = pool.submit(render_terrain, grid, sd.terrain_png, unit_name=units["horizontal"], metres_per_unit=units["metres_per_unit"])
        grid.write(sd.terrain_tif, names=BANDS, cog=cog)
        report["timings"]["write_tif_s"] = time.perf_counter() - t1
        png.result()
    report["timings"]["write_s"] = time.perf_counter() - t1
    report["timings"]["cpu_s"]["write"] = time.process_time() - c1
    report["timings"]["total_s"] = time.perf_counter() - t0
    report["outputs"] = {"terrain_tif": str(sd.terrain_tif), "terrain_png": str(sd.terrain_png), "cog": cog}
    write_report(sd.rasterize_report, report)
    cov = report["coverage"]
    ui.info(
        f"terrain.tif: {report['shape']['cols']} x {report['shape']['rows']} cells at {report['resolution']['metres']:g} m in {report['crs']['name']}"
        f" ({units['horizontal']}); covered {cov['covered_fraction']:.1%}, filled {cov['filled_fraction']:.2%},"
        f" traversable {cov['traversable_fraction']:.1%}; {report['unfilled_gaps']['count']} unfilled gaps"
    )
    for note in report["notes"]:
        ui.info(f"note: {note}")
    if report["crs"]["vertical"]["datum"] == "unknown":
        ui.info("note: the file has no vertical CRS: heights keep its datum (tagged unknown, in metres); --vertical-crs declares it")
    for warning in report["warnings"]:
        ui.info(f"[yellow]warning:[/yellow] {warning}")
    ui.debug(f"timings: {report['timings']}")
