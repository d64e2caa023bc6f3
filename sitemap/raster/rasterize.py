"""The rasterize stage as a library call: LAS/LAZ -> SiteGrid of terrain bands + report.

Three passes, memory bounded by the chunk and the tile, not the cloud:

1. read: decode, reproject (pyproj) and bin each point by absolute cell into tile
   files on disk, the file cut into parts read in parallel by this process and
   worker processes (:mod:`sitemap.raster.readpass`, :mod:`sitemap.raster.tiles`);
2. cells: each tile's points -> per-cell statistics (:mod:`sitemap.raster.gridding`),
   one dask task a tile;
3. bands: each block of tiles (2 x 2 at the default tile and halo) with a halo of
   neighbouring cells -> ground filter, hole filling, slope/step/roughness,
   traversable; one dask task a block (:func:`band_groups`), the CPU seconds of each
   band in the report's ``timings.bands_cpu_s``.

Tiles sit at fixed absolute positions and every reduction is order-free, so the
bands are bit-identical whatever the chunk size or the number of workers.
"""

from __future__ import annotations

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
from pyproj import CRS

from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile
from sitemap.raster import fill, ground, readpass, traversability
from sitemap.raster.bandunits import terrain_units
from sitemap.raster.config import RasterConfig
from sitemap.raster.gridding import CELL_BANDS, cell_statistics, empty_statistics
from sitemap.raster.readpass import ReadJob
from sitemap.raster.source import APPROX_CUBE_M, CloudSource, Heights, Reprojector, Units, area_of_use_warnings, choose_grid_crs, crs_units, open_cloud
from sitemap.raster.tiles import Z_BIAS, Z_STEPS, CellBounds, cell_slices, tile_bands

BANDS = (
    "elevation",
    "ground",
    "elevation_min",
    "elevation_max",
    "count",
    "stddev",
    "slope",
    "step",
    "roughness",
    "height_above_ground",
    "traversable",
    "filled",
)


Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class TileParams:
    """Everything a tile task needs (small and picklable, for dask.distributed)."""

    directory: str
    tile_cells: int
    ring: int  # neighbouring tiles loaded on each side
    halo: int  # cells beyond the tile that influence it
    resolution_m: float
    unit_m: float  # metres per height unit (= per horizontal unit for the grids we make)
    config: RasterConfig
    machine: MachineProfile
    cells: tuple[int, int, int, int] = (0, -1, 0, -1)  # grid extent: i_min, i_max, j_min, j_max
    group: int = 1  # tiles a side sharing one ground filter run (band_groups)


@dataclass
class RasterResult:
    grid: SiteGrid
    report: dict[str, Any] = field(default_factory=dict)


def halo_for(cfg: RasterConfig, machine: MachineProfile) -> int:
    res = cfg.resolution
    lim = machine.traversability
    nb = max(traversability.window_cells(lim.step_window, res), traversability.window_cells(lim.roughness_window, res)) // 2 + 1
    hole = int(math.floor(cfg.fill.max_hole / res + 1e-9)) + 2
    return ground.halo_cells(cfg.ground, res, cfg.tile_cells) + hole + nb


# -- tasks ----------------------------------------------------------------------------
def _a_path(directory: str, tile: tuple[int, int]) -> Path:
    return Path(directory) / f"cells_{tile[0]}_{tile[1]}.npy"


def _b_path(directory: str, tile: tuple[int, int]) -> Path:
    return Path(directory) / f"bands_{tile[0]}_{tile[1]}.npy"


def cells_task(tile: tuple[int, int], p: TileParams) -> tuple[int, int]:
    """Pass 2 for one tile: points -> stacked per-cell statistics on disk."""
    T = p.tile_cells
    stats = empty_statistics(T * T)
    scratch = Path(p.directory) / f"bands_{tile[0]}_{tile[1]}"
    # the tile's points a band of rows at a time when it is dense: memory bounded by tile_points
    for keys in tile_bands(readpass.tile_files(p.directory, tile), T, p.config.tile_points, scratch):
        for sl in cell_slices(keys, p.config.chunk_points):  # temporaries bounded by the chunk, not the tile
            cell_statistics(keys[sl], T * T, p.config.top, p.unit_m, out=stats)
        del keys
    if scratch.exists():
        scratch.rmdir()
    stats = stats.reshape(len(CELL_BANDS), T, T)
    np.save(_a_path(p.directory, tile), stats.astype(np.float32))  # the output is float32: half the disk traffic
    return tile


def _clip(lo: int, hi: int, vlo: int, vhi: int) -> tuple[int, int]:
    return max(lo, vlo), max(min(hi, vhi), max(lo, vlo))


def _ground_window(tile: tuple[int, int], p: TileParams) -> tuple[slice, slice]:
    """The window (rows, cols of the tile's mosaic) the ground filter of ``tile`` runs on:
    the tile plus its halo, clipped to the grid and widened to the coarse blocks."""
    T, r = p.tile_cells, p.ring
    size = (2 * r + 1) * T
    gb = p.cells
    # Grid extent in mosaic coordinates (column c <-> i = (ti - r) T + c; row q <-> j = (tj + r) T + T - 1 - q).
    vc0, vc1 = gb[0] - (tile[0] - r) * T, gb[1] - (tile[0] - r) * T + 1
    vr0, vr1 = (tile[1] + r) * T + T - 1 - gb[3], (tile[1] + r) * T + T - gb[2]
    k0, k1 = r * T, r * T + T
    rr = _clip(k0 - p.halo, k1 + p.halo, max(0, vr0), min(size, vr1))
    cc = _clip(k0 - p.halo, k1 + p.halo, max(0, vc0), min(size, vc1))
    # The ground filter's coarse blocks sit at multiples of ``block`` from the mosaic
    # origin (a tile corner); widening the window to them only adds empty cells.
    block = ground.windows(p.config.ground, p.config.resolution, T).block
    return tuple(slice(a // block * block, min(size, -(-b // block) * block)) for a, b in (rr, cc))  # type: ignore[return-value]


def group_tiles(halo: int, tile_cells: int) -> int:
    """Tiles a side that share one ground filter run. The filter's window is the tiles plus
    the halo on each side, so one tile alone (512 cells, a 331-cell halo) filters 5x its
    own cells; 2 x 2 tiles filter 2.7x theirs. Capped at ~2048 cells a side (memory)."""
    return max(1, min(math.ceil(2 * halo / tile_cells), max(1, 2048 // tile_cells)))


def _abs_window(tile: tuple[int, int], p: TileParams) -> tuple[int, int, int, int]:
    """:func:`_ground_window` in absolute cells: i_lo, i_hi (exclusive), j_lo, j_hi (exclusive)."""
    T, r = p.tile_cells, p.ring
    rows, cols = _ground_window(tile, p)
    # Column c of t's mosaic is i = (ti - r) T + c, row q is j = (tj + r) T + T - 1 - q.
    top = (tile[1] + r) * T + T
    return cols.start + (tile[0] - r) * T, cols.stop + (tile[0] - r) * T, top - rows.stop, top - rows.start


def _union(windows: list[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
    return min(w[0] for w in windows), max(w[1] for w in windows), min(w[2] for w in windows), max(w[3] for w in windows)


def band_groups(tiles: list[tuple[int, int]], p: TileParams) -> list[tuple[tuple[int, int], ...]]:
    """The tiles in groups that share one ground filter run: the ``p.group`` x ``p.group``
    blocks of tiles from the grid's corner, and blocks whose windows are the same
    cells (a site smaller than the halo: every tile's window is the whole grid) merged.
    The grouping depends only on the grid and the config, never on the workers; and the
    filter is local within the halo, so a tile's bands agree with those of a tile filtered
    alone up to the last bits of the box filters (tests/test_raster_robust.py)."""
    G = max(1, p.group)
    # Blocks counted from the grid's first tile, so a grid of 4 x 4 tiles makes 4 blocks, not 9.
    t0 = (p.cells[0] // p.tile_cells, p.cells[2] // p.tile_cells)
    blocks: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for t in tiles:
        blocks.setdefault(((t[0] - t0[0]) // G, (t[1] - t0[1]) // G), []).append(t)
    groups: dict[tuple[int, ...], list[tuple[int, int]]] = {}
    for block in blocks.values():
        groups.setdefault(_union([_abs_window(t, p) for t in block]), []).extend(block)
    return [tuple(g) for g in groups.values()]


class _Clock:
    """CPU seconds of this thread per band (threads overlap, so wall time would not add up)."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}
        self._t = time.thread_time()

    def lap(self, name: str) -> None:
        now = time.thread_time()
        self.spent[name] = self.spent.get(name, 0.0) + now - self._t
        self._t = now


def bands_task(tiles: tuple[tuple[int, int], ...], p: TileParams) -> dict[str, Any]:
    """Pass 3 for a group of tiles sharing one ground window (see :func:`band_groups`):
    their cells plus a halo from the neighbours -> output bands on disk, one file a tile.
    Returns the tiles' counts and the CPU seconds of each band.

    Cells outside the grid hold no points, so every window is clipped to the grid;
    the filters treat unknown cells as absent, which makes the clip exact.
    """
    clock = _Clock()
    lead = tiles[0]
    T = p.tile_cells
    cfg = p.config
    # The lead's mosaic reaches every tile of the group and its halo.
    r = p.ring + max(max(abs(t[0] - lead[0]), abs(t[1] - lead[1])) for t in tiles)
    size = (2 * r + 1) * T
    need = ("elevation", "low", "sparse")
    i_lo, i_hi, j_lo, j_hi = _union([_abs_window(t, p) for t in tiles])
    top = (lead[1] + r) * T + T
    W = (slice(top - j_hi, top - j_lo), slice(i_lo - (lead[0] - r) * T, i_hi - (lead[0] - r) * T))
    pg = replace(p, ring=r)
    mosaic = {n: np.full((W[0].stop - W[0].start, W[1].stop - W[1].start), np.nan) for n in need}
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            rs, cs = (r - dy) * T, (dx + r) * T  # north is up: higher tj -> upper rows
            rr, cc = _clip(rs, rs + T, W[0].start, W[0].stop), _clip(cs, cs + T, W[1].start, W[1].stop)
            if rr[1] <= rr[0] or cc[1] <= cc[0]:
                continue
            path = _a_path(p.directory, (lead[0] + dx, lead[1] + dy))
            if not path.exists():
                continue
            a = np.load(path, mmap_mode="r")
            for n in need:
                mosaic[n][rr[0] - W[0].start : rr[1] - W[0].start, cc[0] - W[1].start : cc[1] - W[1].start] = a[
                    CELL_BANDS.index(n), rr[0] - rs : rr[1] - rs, cc[0] - cs : cc[1] - cs
                ]
    elev, low = mosaic["elevation"], mosaic["low"]
    clock.lap("load")
    lone = lone_cells(elev, mosaic["sparse"] > 0, cfg.top.gap / p.unit_m)
    elev = np.where(lone, np.nan, elev)
    low = np.where(lone, np.nan, low)
    clock.lap("lone_cells")
    spike = cfg.ground.spike_depth / p.unit_m
    low = np.where(ground.low_spikes(low, spike), np.nan, low)
    clock.lap("low_spikes")
    ground_, objects = ground.bare_earth(low, cfg.ground, cfg.resolution, p.unit_m, T)
    clock.lap("ground_filter")
    out = []
    for t in tiles:
        kr, kc = (r - (t[1] - lead[1])) * T, (r + (t[0] - lead[0])) * T  # t's core in the lead's mosaic
        out.append(_tile_bands(t, lead, pg, W, (kr, kc), elev, ground_, objects, lone, size, clock))
    return {"tiles": out, "cpu_s": clock.spent, "window_cells": (W[0].stop - W[0].start) * (W[1].stop - W[1].start)}


def _tile_bands(tile, lead, p: TileParams, W, k, elev, ground_, objects, lone, size, clock: _Clock) -> dict[str, int]:
    """Hole filling, slope/step/roughness and traversability of one tile from the ground
    window ``W`` (mosaic coordinates, ``k`` = the tile's core corner in them)."""
    T = p.tile_cells
    cfg, lim = p.config, p.machine.traversability
    kr, kc = k
    gb, r = p.cells, p.ring
    # Grid extent in the lead's mosaic coordinates (column c <-> i = (ti - r) T + c; row q <-> j = (tj + r) T + T - 1 - q).
    vc0, vc1 = gb[0] - (lead[0] - r) * T, gb[1] - (lead[0] - r) * T + 1
    vr0, vr1 = (lead[1] + r) * T + T - 1 - gb[3], (lead[1] + r) * T + T - gb[2]

    def window(margin: int) -> tuple[slice, slice]:
        rr = _clip(kr - margin, kr + T + margin, max(0, vr0), min(size, vr1))
        cc = _clip(kc - margin, kc + T + margin, max(0, vc0), min(size, vc1))
        return slice(*rr), slice(*cc)

    core_path = _a_path(p.directory, tile)
    core = np.load(core_path) if core_path.exists() else None
    # The rest needs only the core plus the hole and window reach: a smaller window.
    max_cells = int(math.floor(cfg.fill.max_hole / cfg.resolution + 1e-9))
    w_r = traversability.window_cells(lim.roughness_window, cfg.resolution)
    w_s = traversability.window_cells(lim.step_window, cfg.resolution)
    V = window(max_cells + 2 + max(w_r, w_s) // 2 + 1)
    sub = (slice(V[0].start - W[0].start, V[0].stop - W[0].start), slice(V[1].start - W[1].start, V[1].stop - W[1].start))
    elev, ground_, objects, lone = elev[sub], ground_[sub], objects[sub], lone[sub]
    clock.lap("load")

    # Each band is filled where its own surroundings are continuous: the ground is
    # filled beside a wall (objects removed) where the top surface steps and is not.
    rim = cfg.fill.max_rim_residual / p.unit_m
    holes_e = fill.small_holes(np.isfinite(elev), max_cells, elev, rim)
    holes_g = fill.small_holes(np.isfinite(ground_), max_cells, ground_, rim)
    elev_f = fill.fill_holes(elev, holes_e, max_cells, cfg.fill.smoothing_iterations)
    ground_f = fill.fill_holes(ground_, holes_g, max_cells, cfg.fill.smoothing_iterations)
    filled = (holes_e & np.isfinite(elev_f)) | (holes_g & np.isfinite(ground_f))
    clock.lap("fill")

    cell_h = cfg.resolution / p.unit_m  # cell size in height units
    slope = traversability.slope_deg(ground_f, w_r, cell_h)
    clock.lap("slope")
    rough = traversability.roughness(elev_f, w_r)
    clock.lap("roughness")
    stp = traversability.step(elev_f, w_s)
    clock.lap("step")
    hag = elev_f - ground_f
    trav = traversability.traversable(slope, stp, rough, hag, lim, p.unit_m)
    clock.lap("traversable")

    if core is None:
        core = np.full((len(CELL_BANDS), T, T), np.nan)
        for n in ("count", "strays", "sparse"):
            core[CELL_BANDS.index(n)] = 0.0
    out = np.full((len(BANDS), T, T), np.nan, dtype=np.float32)
    for n in ("elevation_min", "elevation_max", "count", "stddev"):
        out[BANDS.index(n)] = core[CELL_BANDS.index(n)]
    out[BANDS.index("traversable")] = 0.0
    out[BANDS.index("filled")] = 0.0
    # Paste the part of V that is inside the core.
    cr = _clip(V[0].start, V[0].stop, kr, kr + T)
    cc = _clip(V[1].start, V[1].stop, kc, kc + T)
    src = (slice(cr[0] - V[0].start, cr[1] - V[0].start), slice(cc[0] - V[1].start, cc[1] - V[1].start))
    dst = (slice(cr[0] - kr, cr[1] - kr), slice(cc[0] - kc, cc[1] - kc))
    for n, band in (
        ("elevation", elev_f),
        ("ground", ground_f),
        ("slope", slope),
        ("step", stp),
        ("roughness", rough),
        ("height_above_ground", hag),
        ("traversable", trav),
        ("filled", filled),
    ):
        out[BANDS.index(n)][dst] = band[src]
    np.save(_b_path(p.directory, tile), out)
    clock.lap("save")
    return {
        "lone": int(lone[src].sum()),
        "objects": int(objects[src].sum()),
        "objects_without_ground": int((np.isfinite(elev[src]) & ~np.isfinite(ground_[src])).sum()),
        "strays": int(core[CELL_BANDS.index("strays")].sum()),
    }


def lone_cells(elev: np.ndarray, sparse: np.ndarray, gap: float) -> np.ndarray:
    """Sparse cells (too few points to judge) that are isolated strays: more than
    ``gap`` above every measured neighbour, or without one; or, beside a cell that has
    a surface of its own (not sparse), within ``gap`` of no neighbour at all: the odd
    points a vertical face throws into the cells next to it (sensor noise, mixed
    pixels). Where every cell is sparse (an aerial survey at 10 cm) only the first
    test applies, so the ground seen through a canopy is kept."""
    if not sparse.any():
        return np.zeros(elev.shape, dtype=bool)
    rows, cols = elev.shape
    pad = np.pad(elev, 1, constant_values=np.nan)
    dense = np.pad(np.isfinite(elev) & ~sparse, 1)
    near = np.zeros(elev.shape, dtype=bool)
    dense_nb = np.zeros(elev.shape, dtype=bool)
    nb_max = np.full(elev.shape, -np.inf)
    with np.errstate(invalid="ignore"):
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr or dc:
                    nb = pad[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
                    near |= np.abs(nb - elev) <= gap
                    nb_max = np.fmax(nb_max, nb)
                    dense_nb |= dense[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
        isolated = (elev > nb_max + gap) | np.isinf(nb_max) | (dense_nb & ~near)
    return sparse & np.isfinite(elev) & isolated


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


# -- the steps and their products ----------------------------------------------------------
@dataclass
class RasterInput:
    """Step 0: the cloud's header and CRS records, the grid CRS, the point transform and the
    grid the header implies (checked before anything is allocated)."""

    source: CloudSource
    src_crs: CRS
    grid_crs: CRS
    crs_reason: str
    heights: Heights
    units: Units
    res: float  # grid resolution in grid CRS units (metres)
    reproject: Reprojector
    resolution_reason: str = "the resolution parameter"
    estimate: dict[str, float] = field(default_factory=dict)  # from the header: extent, cells, points a cell
    warnings: list[str] = field(default_factory=list)


@dataclass
class BandsProduct:
    """Steps 2-3: the tiles with points, the tiles computed and their counts."""

    tiles_with_points: list[tuple[int, int]]
    tiles_computed: list[tuple[int, int]]
    lone: int = 0
    objects: int = 0
    objects_without_ground: int = 0
    strays: int = 0


# Heights outside this range (m, WGS84 ellipsoidal) are not on the Earth's surface:
# the Dead Sea shore is at about -430 m, Everest at 8 850 m.
EARTH_HEIGHTS_M = (-500.0, 9000.0)
NICE_STEPS = (1.0, 2.0, 2.5, 5.0)  # x 10^k: the resolutions "auto" picks from


def open_input(path: str | Path, cfg: RasterConfig, bounds: tuple[float, float, float, float] | None = None) -> tuple[RasterInput, RasterConfig]:
    """Read the header and CRS records, choose the grid CRS and the resolution, check the grid
    the header implies; SitemapError for a bad file or parameter. Returns the config with a
    numeric resolution (``auto`` resolved)."""
    source = open_cloud(path)
    if source.point_count == 0:
        raise SitemapError("contains no points", source.path)
    if bounds is not None:
        xmin, ymin, xmax, ymax = bounds
        if not (xmax > xmin and ymax > ymin):
            raise SitemapError(f"bounds: need xmin < xmax and ymin < ymax, got {bounds}", param="bounds")
    src_crs, grid_crs, crs_reason, heights = choose_grid_crs(source, cfg.crs, cfg.vertical_crs)
    try:
        reproject = Reprojector(src_crs, grid_crs, cfg.transform_tolerance, heights.z_to_m)
    except SitemapError as exc:  # the vertical datum cannot be converted: name the file
        raise SitemapError(exc.problem, source.path, param=exc.param) from None
    units = crs_units(grid_crs)
    inp = RasterInput(source, src_crs, grid_crs, crs_reason, heights, units, 0.0, reproject, warnings=area_of_use_warnings(source, src_crs, grid_crs))
    extent, h = _header_extent(inp, bounds)
    if not (EARTH_HEIGHTS_M[0] <= h <= EARTH_HEIGHTS_M[1]):
        raise SitemapError(
            f"heights about {h:.0f} m ({heights.datum}) after conversion from '{src_crs.name}': not on the Earth "
            f"({EARTH_HEIGHTS_M[0]:g}..{EARTH_HEIGHTS_M[1]:g} m); is the crs right?",
            source.path,
            param="crs",
        )
    cfg = choose_resolution(inp, cfg, extent)
    inp.res = cfg.resolution / units.horizontal_m  # type: ignore[operator]
    return inp, cfg


def _header_extent(inp: RasterInput, bounds: tuple[float, float, float, float] | None) -> tuple[tuple[float, float, float, float], float]:
    """The header's bounding box in the grid CRS (its 8 corners transformed), cropped to
    ``bounds``, and the height of its centre."""
    lo, hi = inp.source.mins, inp.source.maxs
    corners = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)] + [list((lo + hi) / 2)])
    x, y, z = inp.reproject(corners[:, 0].copy(), corners[:, 1].copy(), corners[:, 2].copy())
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.isfinite(z[-1])):
        raise SitemapError(f"header bounds do not transform to the grid CRS '{inp.grid_crs.name}'; is the crs right?", inp.source.path, param="crs")
    box = (float(x.min()), float(y.min()), float(x.max()), float(y.max()))
    if bounds is not None:
        box = (max(box[0], bounds[0]), max(box[1], bounds[1]), min(box[2], bounds[2]), min(box[3], bounds[3]))
        box = (box[0], box[1], max(box[0], box[2]), max(box[1], box[3]))
    return box, float(z[-1])


def _cells(extent: tuple[float, float, float, float], res: float) -> int:
    return max(1, math.ceil((extent[2] - extent[0]) / res)) * max(1, math.ceil((extent[3] - extent[1]) / res))


def auto_resolution(extent: tuple[float, float, float, float], points: int, per_cell: float, max_cells: int) -> float:
    """The 1-2-2.5-5 resolution (m) nearest, in log scale, to ``per_cell`` points a cell over
    ``extent``, coarsened until the grid has at most ``max_cells`` cells."""
    area = max((extent[2] - extent[0]) * (extent[3] - extent[1]), 1e-6)
    raw = math.sqrt(area * per_cell / max(points, 1))
    nice = sorted(s * 10.0**k for k in range(-3, 6) for s in NICE_STEPS)
    res = min(nice, key=lambda r: abs(math.log(r / raw)))
    while _cells(extent, res) > max_cells:
        res = next(r for r in nice if r > res)
    return res


def choose_resolution(inp: RasterInput, cfg: RasterConfig, extent: tuple[float, float, float, float]) -> RasterConfig:
    """``cfg`` with ``auto`` resolved; SitemapError (in well under a second, nothing allocated)
    when the grid is larger than ``max_cells`` or sparser than ``min_points_per_cell``."""
    n = inp.source.point_count
    suggested = auto_resolution(extent, n, cfg.auto_points_per_cell, cfg.max_cells)
    if cfg.resolution == "auto":
        cfg = cfg.model_copy(update={"resolution": suggested})
        inp.resolution_reason = f"auto: about {cfg.auto_points_per_cell:g} points a cell over the header's extent"
    res = float(cfg.resolution)  # type: ignore[arg-type]
    cells = _cells(extent, res)
    density = n / cells
    w, h = extent[2] - extent[0], extent[3] - extent[1]
    inp.estimate = {"extent_m": [w, h], "cells": cells, "points_per_cell": density, "suggested_resolution_m": suggested}
    if cells > cfg.max_cells or density < cfg.min_points_per_cell:
        why = f"more than max_cells {cfg.max_cells:,}" if cells > cfg.max_cells else f"fewer than min_points_per_cell {cfg.min_points_per_cell:g}"
        raise SitemapError(
            f"a {res:g} m grid over the header's {w:,.0f} x {h:,.0f} m extent is {cells:,} cells for {n:,} points "
            f"({density:.3g} points a cell, {why}); set resolution to {suggested:g} (about "
            f"{n / _cells(extent, suggested):.2g} points a cell) or to auto",
            inp.source.path,
            param="resolution",
        )
    return cfg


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
    spill: readpass.ReadSummary, params: TileParams, workers: int, client: Any, progress: Progress | None, timings: dict[str, float]
) -> BandsProduct:
    """Steps 2 and 3: the cells of every tile holding points, then the bands of every grid
    tile within reach of data (hole filling can reach one tile over)."""
    T = params.tile_cells
    i0, i1, j0, j1 = params.cells
    t0 = time.perf_counter()
    a_tiles = sorted(spill.tiles)
    _run(cells_task, a_tiles, params, workers, client, progress, "cells")
    timings["cells_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    near = {(a + dx, b + dy) for a, b in a_tiles for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
    b_tiles = sorted(t for t in near if i0 // T <= t[0] <= i1 // T and j0 // T <= t[1] <= j1 // T)
    out = BandsProduct(a_tiles, b_tiles)
    groups = band_groups(b_tiles, params)
    cpu: dict[str, float] = {}
    window = 0
    for group in _run(bands_task, groups, params, workers, client, progress, "bands"):
        for s in group["tiles"]:
            out.lone += s["lone"]
            out.objects += s["objects"]
            out.objects_without_ground += s["objects_without_ground"]
            out.strays += s["strays"]
        for k, v in group["cpu_s"].items():
            cpu[k] = cpu.get(k, 0.0) + v
        window += group["window_cells"]
    timings["bands_s"] = time.perf_counter() - t1
    # CPU seconds of each band summed over the tasks (their threads overlap in wall time).
    timings["bands_cpu_s"] = {k: round(v, 4) for k, v in cpu.items()}
    timings["bands_groups"] = len(groups)
    timings["bands_ground_window_cells"] = window
    return out


def assemble(inp: RasterInput, cb: CellBounds, bands: BandsProduct, work: Path, T: int) -> SiteGrid:
    """The grid from the tiles' band files."""
    res = inp.res
    rows, cols = cb.j_max - cb.j_min + 1, cb.i_max - cb.i_min + 1
    transform = Affine(res, 0.0, cb.i_min * res, 0.0, -res, (cb.j_max + 1) * res)
    arrays = {n: np.full((rows, cols), np.nan, dtype=np.float32) for n in BANDS}
    for n in ("count", "traversable", "filled"):
        arrays[n][:] = 0.0
    for t in bands.tiles_computed:
        data = np.load(_b_path(str(work), t))
        # Tile row 0 is absolute j = tj*T + T-1; grid row 0 is j_max.
        g_r0 = cb.j_max - (t[1] * T + T - 1)
        g_c0 = t[0] * T - cb.i_min
        r0, c0 = max(0, g_r0), max(0, g_c0)
        r1, c1 = min(rows, g_r0 + T), min(cols, g_c0 + T)
        if r1 <= r0 or c1 <= c0:
            continue
        for k, n in enumerate(BANDS):
            arrays[n][r0:r1, c0:c1] = data[k, r0 - g_r0 : r1 - g_r0, c0 - g_c0 : c1 - g_c0]
    grid_crs_2d = inp.grid_crs.sub_crs_list[0] if inp.grid_crs.is_compound else inp.grid_crs
    return SiteGrid(grid_crs_2d, transform, (rows, cols), arrays)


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
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    inp, cfg = open_input(path, cfg, bounds)
    if scheduler is None:
        readpass.warm_up(workers, inp.source.point_count, cfg.chunk_points)
    T = cfg.tile_cells
    halo = halo_for(cfg, machine)
    work = _work_dir(tmp_dir)
    client = None
    try:
        client = _connect(scheduler)
        spill = read_points(inp, cfg, bounds, work, workers, client, progress)
        timings["read_s"] = time.perf_counter() - t0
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
        bands = compute_bands(spill, params, workers, client, progress, timings)
        t2 = time.perf_counter()
        grid = assemble(inp, cb, bands, work, T)
        timings["assemble_s"] = time.perf_counter() - t2
    finally:
        if isinstance(scheduler, str) and client is not None:
            client.close()
        shutil.rmtree(work, ignore_errors=True)
    run = {"workers": workers, "scheduler": _scheduler_name(scheduler, workers), "halo_cells": halo}
    report = build_report(inp, cfg, spill, bands, grid, run, timings)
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


# -- the report, from the products --------------------------------------------------------
def build_report(
    inp: RasterInput, cfg: RasterConfig, spill: readpass.ReadSummary, bands: BandsProduct, grid: SiteGrid, run: dict[str, Any], timings: dict[str, float]
) -> dict[str, Any]:
    """rasterize_report.json's content (the CLI adds outputs and write timings)."""
    rows, cols = grid.shape
    report: dict[str, Any] = {
        "input": str(inp.source.path),
        "input_points": inp.source.point_count,
        "las_version": inp.source.version,
        "point_format": inp.source.point_format,
        "source_crs": {"name": inp.src_crs.name, "epsg": inp.src_crs.to_epsg(), "record": inp.source.crs_record},
        "crs": _crs_report(inp, cfg, grid, spill),
        "resolution": {"metres": cfg.resolution, "crs_units": inp.res, "chosen_by": inp.resolution_reason, "header_estimate": inp.estimate},
        "extent": dict(zip(("xmin", "ymin", "xmax", "ymax"), grid.bounds)),
        "shape": {"rows": rows, "cols": cols},
        "cells": rows * cols,
        "points": {
            "read": spill.read,
            "used": spill.points - bands.strays,
            "strays_rejected": bands.strays,
            "outside_bounds": spill.outside,
            "non_finite": spill.non_finite,
            "height_out_of_range": spill.height_out_of_range,
        },
        "coverage": _coverage_report(grid, bands),
        "unfilled_gaps": fill.gaps(np.isfinite(grid["elevation"]), cfg.resolution),
        "height_range": {n: _range(grid[n]) for n in ("elevation", "ground")},
        "tiles": {"cells": cfg.tile_cells, "halo_cells": run["halo_cells"], "with_points": len(bands.tiles_with_points), "computed": len(bands.tiles_computed)},
        "chunks": spill.chunks,
        "chunk_points": cfg.chunk_points,
        "read_parts": spill.parts,
        "workers": run["workers"],
        "scheduler": run["scheduler"],
        "notes": list(inp.source.notes),
        "warnings": list(inp.warnings),
        "timings": timings,
    }
    return report


def _crs_report(inp: RasterInput, cfg: RasterConfig, grid: SiteGrid, spill: readpass.ReadSummary) -> dict[str, Any]:
    units, reproject = inp.units, inp.reproject
    approx = None
    if reproject.approximate:
        approx = {
            "tolerance_m": cfg.transform_tolerance,
            "cube_m": APPROX_CUBE_M,
            "points": spill.approx_points,
            "exact_fallback_points": spill.approx_exact_points,
            "cubes": spill.approx_cubes,
            "cubes_failed": spill.approx_cubes_failed,
            "max_check_error_m": spill.approx_max_check_error * units.vertical_m,
        }
    return {
        "name": grid.crs.name,
        "epsg": grid.crs.to_epsg(),
        "wkt": grid.crs.to_wkt(),
        "chosen_by": inp.crs_reason,
        "units": {"horizontal": units.horizontal_name, "vertical": units.vertical_name, "metres_per_unit": units.horizontal_m},
        "heights": heights_text(inp.heights),
        "vertical": {"datum": inp.heights.datum, "source": inp.heights.source, "record": inp.heights.record, "grids": reproject.grids},
        "reprojected": not reproject.identity,
        "transform": reproject.description,
        "approximate_transform": approx,
    }


def heights_text(h: Heights) -> str:
    """What terrain.tif's heights are, as its ``heights`` tag and the report say it."""
    if h.ellipsoidal:
        return f"WGS84 ellipsoidal (EPSG:4979), m; from {h.source}"
    return f"unknown vertical datum (the point cloud has no vertical CRS), m; {h.source}"


def _coverage_report(grid: SiteGrid, bands: BandsProduct) -> dict[str, Any]:
    n_cells = grid.shape[0] * grid.shape[1]
    covered = np.isfinite(grid["elevation"])
    measured = int((grid["count"] > 0).sum())
    filled = int(grid["filled"].sum())
    return {
        "measured_cells": measured,
        "measured_fraction": float(measured / n_cells),
        "covered_fraction": float(covered.sum() / n_cells),
        "filled_cells": filled,
        "filled_fraction": float(filled / n_cells),
        "traversable_fraction": float(grid["traversable"].sum() / n_cells),
        "object_cells": bands.objects,
        "objects_without_ground": bands.objects_without_ground,
        "lone_cells_dropped": bands.lone,
    }


def _range(a: np.ndarray) -> list[float] | None:
    return [float(np.nanmin(a)), float(np.nanmax(a))] if np.isfinite(a).any() else None


__all__ = ["BANDS", "RasterResult", "rasterize"]
