"""The rasterize stage as a library call: LAS/LAZ -> SiteGrid of terrain bands + report.

Step 0 checks the input (:mod:`sitemap.raster.inputs`), then three passes, memory
bounded by the chunk and the tile, not the cloud:

1. read: decode, reproject (pyproj) and bin each point by absolute cell into tile
   files on disk, the file cut into parts read in parallel by this process and
   worker processes (:mod:`sitemap.raster.readpass`, :mod:`sitemap.raster.tiles`);
2. cells: each tile's points -> per-cell statistics (:mod:`sitemap.raster.gridding`),
   one dask task a tile (:func:`sitemap.raster.tasks.cells_task`);
3. bands: each block of tiles (2 x 2 at the default tile and halo) with a halo of
   neighbouring cells -> ground filter, hole filling, slope/step/roughness,
   traversable; one dask task a block (:func:`sitemap.raster.layout.band_groups`,
   :func:`sitemap.raster.tasks.bands_task`), the CPU seconds of each band in the
   report's ``timings.bands_cpu_s``.

The tiles' bands are then assembled into one grid and the report is built
(:mod:`sitemap.raster.report`). Tiles sit at fixed absolute positions and every
reduction is order-free, so the bands are bit-identical whatever the chunk size or
the number of workers.
"""

from __future__ import annotations

import functools
import math
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from affine import Affine

from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile
from sitemap.raster import readpass
from sitemap.raster.bandunits import BANDS, terrain_units
from sitemap.raster.config import RasterConfig
from sitemap.raster.inputs import RasterInput, open_input
from sitemap.raster.layout import TileParams, band_groups, bands_path, choose_group, group_tiles, halo_for
from sitemap.raster.readpass import ReadJob
from sitemap.raster.report import build_report
from sitemap.raster.tasks import BandsProduct, bands_task, cells_task
from sitemap.raster.tiles import Z_BIAS, Z_STEPS, CellBounds

Progress = Callable[[str, int, int], None]


@dataclass
class RasterResult:
    grid: SiteGrid
    report: dict[str, Any] = field(default_factory=dict)


# -- orchestration ---------------------------------------------------------------------
def _run(func: Callable, tiles: list, params: TileParams, workers: int, scheduler: Any, progress: Progress | None, label: str) -> list:
    """``func(tile, params)`` for every tile (or group of tiles): one dask task each, run on
    dask's local threaded (or synchronous) scheduler, or as futures on a distributed
    client. The local graph goes straight to ``dask.threaded.get``: ``dask.compute``
    would import dask.distributed (~0.2 s) only to find that no client is running."""
    total = len(tiles)
    if progress:
        progress(label, 0, total)
    if not tiles:
        return []
    keys = [f"{label}-{n}" for n in range(len(tiles))]
    if scheduler is not None:
        from distributed import as_completed

        futures = [scheduler.submit(func, t, params, key=k, pure=False) for t, k in zip(tiles, keys)]
        index = {f.key: n for n, f in enumerate(futures)}
        results: list[Any] = [None] * total
        for done, fut in enumerate(as_completed(futures), start=1):
            results[index[fut.key]] = fut.result()
            if progress:
                progress(label, done, total)
        return results
    import dask.local
    import dask.threaded
    from dask.callbacks import Callback

    count = [0]

    class _Tick(Callback):
        def _posttask(self, key, result, dsk, state, id):  # noqa: A002 - dask's signature
            count[0] += 1
            if progress:
                progress(label, count[0], total)

    graph = {k: (func, t, params) for t, k in zip(tiles, keys)}
    with _Tick():
        if workers <= 1:
            return list(dask.local.get_sync(graph, keys))
        return list(dask.threaded.get(graph, keys, num_workers=workers))


def _bounds_cells(bounds: tuple[float, float, float, float], res: float) -> CellBounds:
    xmin, ymin, xmax, ymax = bounds
    return CellBounds(
        math.floor(xmin / res),
        max(math.floor(xmin / res), math.ceil(xmax / res) - 1),
        math.floor(ymin / res),
        max(math.floor(ymin / res), math.ceil(ymax / res) - 1),
    )


def _work_dir(tmp_dir: str | Path | None) -> Path:
    parent = Path(tmp_dir) if tmp_dir is not None else None
    if parent is not None:
        parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix="sitemap-rasterize-", dir=parent))


def _connect(scheduler: Any) -> Any:
    """A distributed client: ``scheduler`` itself, or a new one for an address string."""
    if not isinstance(scheduler, str):
        return scheduler
    from distributed import Client

    try:
        return Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise SitemapError(f"scheduler {scheduler}: cannot connect ({exc})", param="scheduler") from None


def read_points(
    inp: RasterInput, cfg: RasterConfig, bounds: tuple[float, float, float, float] | None, work: Path, workers: int, client: Any, progress: Progress | None
) -> readpass.ReadSummary:
    """Step 1: decode, reproject and bin the points into tile files under ``work``, in parallel parts."""
    source = inp.source
    job = ReadJob(
        str(source.path),
        inp.src_crs,
        inp.grid_crs,
        inp.res,
        cfg.tile_cells,
        cfg.chunk_points,
        str(work),
        bounds,
        inp.reproject.tolerance * inp.units.vertical_m,
    )
    try:
        spill = readpass.read_all(job, source.point_count, workers, client, (lambda n: progress("read", n, source.point_count)) if progress else None)
    except SitemapError:
        raise
    except Exception as exc:  # laspy, lazrs (LazrsError), OSError, struct errors: the file, not the code
        detail = f"{type(exc).__name__}: {str(exc).splitlines()[0]}" if str(exc).strip() else type(exc).__name__
        raise SitemapError(f"cannot decode points ({detail}); truncated, or a header that claims more points than the file holds?", source.path) from None
    if spill.read == 0:
        raise SitemapError("contains no points", source.path)
    if spill.points == 0:
        if bounds is not None and spill.outside:
            raise SitemapError(f"all {spill.read} points lie outside bounds {list(bounds)} (grid CRS {inp.grid_crs.name})", source.path, param="bounds")
        if spill.height_out_of_range:
            raise SitemapError(
                f"heights beyond +-{Z_BIAS / Z_STEPS:.0f} {inp.units.vertical_name}s after reprojection; is the CRS right?", source.path, param="crs"
            )
        raise SitemapError("no point has finite coordinates after reprojection", source.path)
    return spill


def compute_bands(
    spill: readpass.ReadSummary,
    params: TileParams,
    workers: int,
    client: Any,
    progress: Progress | None,
    timings: dict[str, Any],
    sink: GridBands | None = None,
) -> BandsProduct:
    """Steps 2 and 3: the cells of every tile holding points, then the bands of every grid
    tile within reach of data (hole filling can reach one tile over)."""
    T = params.tile_cells
    i0, i1, j0, j1 = params.cells
    t0, c0 = time.perf_counter(), time.process_time()
    a_tiles = sorted(spill.tiles)
    _run(cells_task, a_tiles, params, workers, client, progress, "cells")
    timings["cells_s"] = time.perf_counter() - t0
    t1, c1 = time.perf_counter(), time.process_time()
    timings["cpu_s"]["cells"] = c1 - c0
    near = {(a + dx, b + dy) for a, b in a_tiles for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
    b_tiles = sorted(t for t in near if i0 // T <= t[0] <= i1 // T and j0 // T <= t[1] <= j1 // T)
    out = BandsProduct(a_tiles, b_tiles)
    params = replace(params, group=choose_group(b_tiles, params))
    groups = band_groups(b_tiles, params)
    # Fewer band tasks than workers (one window over a whole site): threads inside each.
    total = per_task = workers
    if client is not None:
        nthreads = list(client.nthreads().values()) or [1]
        total, per_task = sum(nthreads), max(nthreads)
    params = replace(params, threads=max(1, min(per_task, math.ceil(total / max(1, len(groups))))))
    cpu: dict[str, float] = {}
    window = 0
    task = bands_task if sink is None else functools.partial(bands_task, sink=sink)
    for group in _run(task, groups, params, workers, client, progress, "bands"):
        for s in group["tiles"]:
            out.lone += s["lone"]
            out.objects += s["objects"]
            out.objects_without_ground += s["objects_without_ground"]
            out.strays += s["strays"]
        for k, v in group["cpu_s"].items():
            cpu[k] = cpu.get(k, 0.0) + v
        window += group["window_cells"]
    timings["bands_s"] = time.perf_counter() - t1
    timings["cpu_s"]["bands"] = time.process_time() - c1
    # CPU seconds of each band summed over the tasks (their threads overlap in wall time).
    timings["bands_cpu_s"] = {k: round(v, 4) for k, v in cpu.items()}
    timings["bands_groups"] = len(groups)
    timings["bands_group_tiles"] = params.group
    timings["bands_threads_per_task"] = params.threads
    timings["bands_ground_window_cells"] = window
    return out


class GridBands:
    """The output grid's bands, filled tile by tile: by the band tasks themselves when they
    run in this process (each tile is its own block of the arrays, so threads never write
    the same cells), else from the tiles' band files."""

    def __init__(self, cb: CellBounds, T: int) -> None:
        self.cb, self.T = cb, T
        self.rows, self.cols = cb.j_max - cb.j_min + 1, cb.i_max - cb.i_min + 1
        self.arrays = {n: np.full((self.rows, self.cols), np.nan, dtype=np.float32) for n in BANDS}
        for n in ("count", "traversable", "filled"):
            self.arrays[n][:] = 0.0

    def __call__(self, t: tuple[int, int], data: np.ndarray) -> None:
        T, cb = self.T, self.cb
        # Tile row 0 is absolute j = tj*T + T-1; grid row 0 is j_max.
        g_r0 = cb.j_max - (t[1] * T + T - 1)
        g_c0 = t[0] * T - cb.i_min
        r0, c0 = max(0, g_r0), max(0, g_c0)
        r1, c1 = min(self.rows, g_r0 + T), min(self.cols, g_c0 + T)
        if r1 <= r0 or c1 <= c0:
            return
        for k, n in enumerate(BANDS):
            self.arrays[n][r0:r1, c0:c1] = data[k, r0 - g_r0 : r1 - g_r0, c0 - g_c0 : c1 - g_c0]


def assemble(inp: RasterInput, cb: CellBounds, bands: BandsProduct, work: Path, T: int, sink: GridBands | None = None) -> SiteGrid:
    """The grid from the tiles' band files (or from ``sink``, already filled)."""
    res = inp.res
    if sink is None:
        sink = GridBands(cb, T)
        for t in bands.tiles_computed:
            sink(t, np.load(bands_path(str(work), t)))
    transform = Affine(res, 0.0, cb.i_min * res, 0.0, -res, (cb.j_max + 1) * res)
    grid_crs_2d = inp.grid_crs.sub_crs_list[0] if inp.grid_crs.is_compound else inp.grid_crs
    return SiteGrid(grid_crs_2d, transform, (sink.rows, sink.cols), sink.arrays)


def rasterize(
    path: str | Path,
    config: RasterConfig | None = None,
    machine: MachineProfile | None = None,
    *,
    bounds: tuple[float, float, float, float] | None = None,
    workers: int = 1,
    scheduler: Any = None,
    tmp_dir: str | Path | None = None,
    progress: Progress | None = None,
) -> RasterResult:
    """Rasterize the LAS/LAZ at ``path``; ``bounds`` (grid CRS units) crops; ``scheduler``
    is a ``distributed.Client`` or its address (its workers must see ``tmp_dir``)."""
    cfg = config or RasterConfig()
    machine = machine or MachineProfile()
    # Wall seconds of each step; ``cpu_s``: CPU seconds of each (this process's threads, and
    # for the read the reading parts' own, wherever they ran; a distributed run's cells and
    # bands run elsewhere and are not counted).
    timings: dict[str, Any] = {"cpu_s": {}}
    t0, c0 = time.perf_counter(), time.process_time()
    inp, cfg = open_input(path, cfg, bounds)
    if scheduler is None:
        readpass.warm_up(workers, inp.source.point_count, cfg.chunk_points)
    T = cfg.tile_cells
    halo = halo_for(cfg, machine)
    work = _work_dir(tmp_dir)
    client = None
    try:
        client = _connect(scheduler)
        c_open = time.process_time() - c0
        spill = read_points(inp, cfg, bounds, work, workers, client, progress)
        timings["read_s"] = time.perf_counter() - t0
        timings["cpu_s"]["open"] = c_open
        timings["cpu_s"]["read"] = spill.cpu_s
        cb = _bounds_cells(bounds, inp.res) if bounds is not None else spill.bounds
        assert cb is not None
        params = TileParams(
            str(work),
            T,
            max(1, math.ceil(halo / T)),
            halo,
            cfg.resolution,
            inp.units.vertical_m,
            cfg,
            machine,
            (cb.i_min, cb.i_max, cb.j_min, cb.j_max),
            group_tiles(halo, T),
        )
        sink = GridBands(cb, T) if client is None else None  # a cluster's tasks write files
        bands = compute_bands(spill, params, workers, client, progress, timings, sink)
        t2, c2 = time.perf_counter(), time.process_time()
        grid = assemble(inp, cb, bands, work, T, sink)
        timings["assemble_s"] = time.perf_counter() - t2
        timings["cpu_s"]["assemble"] = time.process_time() - c2
    finally:
        if isinstance(scheduler, str) and client is not None:
            client.close()
        shutil.rmtree(work, ignore_errors=True)
    run = {"workers": workers, "scheduler": _scheduler_name(scheduler, workers), "halo_cells": halo}
    t3, c3 = time.perf_counter(), time.process_time()
    report = build_report(inp, cfg, spill, bands, grid, run, timings)
    timings["report_s"] = time.perf_counter() - t3
    timings["cpu_s"]["report"] = time.process_time() - c3
    grid.units.update(terrain_units("metre"))  # heights are always converted to metres
    grid.tags.update(
        {
            "sitemap_stage": "rasterize",
            "height_units": "metre",
            "vertical_datum": inp.heights.datum,
            "heights": report["crs"]["heights"],
            "resolution_m": str(cfg.resolution),
        }
    )
    return RasterResult(grid, report)


def _scheduler_name(scheduler: Any, workers: int) -> str:
    if isinstance(scheduler, str):
        return scheduler
    return "distributed" if scheduler is not None else ("synchronous" if workers <= 1 else "threads")


__all__ = ["BANDS", "RasterResult", "rasterize"]
