"""The tile tasks of rasterize's passes 2 and 3 (one dask task each, run by
:mod:`sitemap.raster.rasterize`):

- :func:`cells_task`: one tile's points -> per-cell statistics on disk;
- :func:`bands_task`: a group of tiles (:func:`sitemap.raster.layout.band_groups`) with a
  halo of neighbouring cells -> ground filter, hole filling, slope/step/roughness,
  traversable, one band file a tile, and the CPU seconds of each band.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sitemap.raster import fill, ground, readpass, traversability
from sitemap.raster.bandunits import BANDS
from sitemap.raster.gridding import CELL_BANDS, cell_statistics, empty_statistics
from sitemap.raster.layout import TileParams, abs_window, bands_path, cells_path, clip, union
from sitemap.raster.tiles import cell_slices, tile_bands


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
    np.save(cells_path(p.directory, tile), stats.astype(np.float32))  # the output is float32: half the disk traffic
    return tile


class Clock:
    """CPU seconds per band: this thread's, plus what its :class:`Threads` jobs spent on
    other threads (threads overlap, so wall time would not add up)."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}
        self.others = 0.0  # CPU seconds of jobs on other threads since the last lap
        self._t = time.thread_time()

    def lap(self, name: str) -> None:
        now = time.thread_time()
        self.spent[name] = self.spent.get(name, 0.0) + now - self._t + self.others
        self._t, self.others = now, 0.0

    def add(self, spent: dict[str, float]) -> None:
        for k, v in spent.items():
            self.spent[k] = self.spent.get(k, 0.0) + v


class Threads:
    """``map`` over ``n`` threads, or in this thread when ``n`` is 1: the jobs inside one
    band task (the ground filter's openings, the group's tiles) when there are fewer tasks
    than workers. NumPy and SciPy's filters release the GIL. Jobs never share outputs, so
    the result does not depend on ``n``."""

    def __init__(self, n: int, clock: Clock) -> None:
        self.clock = clock
        self._pool = ThreadPoolExecutor(n) if n > 1 else None

    def __enter__(self) -> Threads:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown()

    def map(self, fn: Callable, items: Iterable, count_cpu: bool = True) -> list:
        """``[fn(x) for x in items]``; ``count_cpu``: add the jobs' CPU seconds to the clock's next lap."""
        if self._pool is None:
            return [fn(x) for x in items]

        def run(x: Any) -> tuple[Any, float]:
            t = time.thread_time()
            return fn(x), time.thread_time() - t

        out = list(self._pool.map(run, items))
        if count_cpu:
            self.clock.others += sum(c for _, c in out)
        return [r for r, _ in out]


Sink = Callable[[tuple[int, int], np.ndarray], None]  # (tile, its BANDS x T x T stack)


def bands_task(tiles: tuple[tuple[int, int], ...], p: TileParams, sink: Sink | None = None) -> dict[str, Any]:
    """Pass 3 for a group of tiles sharing one ground window (see :func:`band_groups`):
    their cells plus a halo from the neighbours -> output bands, one file a tile (or
    handed to ``sink``, in the calling process: straight into the grid, no files).
    Returns the tiles' counts and the CPU seconds of each band.

    Cells outside the grid hold no points, so every window is clipped to the grid;
    the filters treat unknown cells as absent, which makes the clip exact.
    """
    clock = Clock()
    lead = tiles[0]
    T = p.tile_cells
    cfg = p.config
    # The lead's mosaic reaches every tile of the group and its halo.
    r = p.ring + max(max(abs(t[0] - lead[0]), abs(t[1] - lead[1])) for t in tiles)
    size = (2 * r + 1) * T
    need = ("elevation", "low", "sparse")
    i_lo, i_hi, j_lo, j_hi = union([abs_window(t, p) for t in tiles])
    top = (lead[1] + r) * T + T
    W = (slice(top - j_hi, top - j_lo), slice(i_lo - (lead[0] - r) * T, i_hi - (lead[0] - r) * T))
    pg = replace(p, ring=r)
    mosaic = {n: np.full((W[0].stop - W[0].start, W[1].stop - W[1].start), np.nan) for n in need}
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            rs, cs = (r - dy) * T, (dx + r) * T  # north is up: higher tj -> upper rows
            rr, cc = clip(rs, rs + T, W[0].start, W[0].stop), clip(cs, cs + T, W[1].start, W[1].stop)
            if rr[1] <= rr[0] or cc[1] <= cc[0]:
                continue
            path = cells_path(p.directory, (lead[0] + dx, lead[1] + dy))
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
    with Threads(p.threads, clock) as threads:
        ground_, objects = ground.bare_earth(low, cfg.ground, cfg.resolution, p.unit_m, T, threads.map)
        clock.lap("ground_filter")

        def one(t: tuple[int, int]) -> tuple[dict[str, int], dict[str, float]]:
            kr, kc = (r - (t[1] - lead[1])) * T, (r + (t[0] - lead[0])) * T  # t's core in the lead's mosaic
            tile_clock = Clock()
            return _tile_bands(t, lead, pg, W, (kr, kc), elev, ground_, objects, lone, size, tile_clock, sink), tile_clock.spent

        done = threads.map(one, tiles, count_cpu=False)  # each tile's clock counts its own thread
    for _, spent in done:
        clock.add(spent)
    out = [counts for counts, _ in done]
    return {"tiles": out, "cpu_s": clock.spent, "window_cells": (W[0].stop - W[0].start) * (W[1].stop - W[1].start)}


def _tile_bands(tile, lead, p: TileParams, W, k, elev, ground_, objects, lone, size, clock: Clock, sink: Sink | None = None) -> dict[str, int]:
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
        rr = clip(kr - margin, kr + T + margin, max(0, vr0), min(size, vr1))
        cc = clip(kc - margin, kc + T + margin, max(0, vc0), min(size, vc1))
        return slice(*rr), slice(*cc)

    core_path = cells_path(p.directory, tile)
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
    valid_g, valid_e = np.isfinite(ground_f), np.isfinite(elev_f)
    moments_g = traversability.mask_moments(valid_g, w_r)
    moments_e = moments_g if np.array_equal(valid_g, valid_e) else traversability.mask_moments(valid_e, w_r)
    clock.lap("plane_moments")
    slope = traversability.slope_deg(ground_f, w_r, cell_h, moments_g)
    clock.lap("slope")
    rough = traversability.roughness(elev_f, w_r, moments_e)
    clock.lap("roughness")
    stp = traversability.step(elev_f, w_s)
    clock.lap("step")
    hag = elev_f - ground_f
    trav = traversability.traversable(slope, stp, rough, hag, lim, p.unit_m)
    clock.lap("traversable")

    cr = clip(V[0].start, V[0].stop, kr, kr + T)
    cc = clip(V[1].start, V[1].stop, kc, kc + T)
    src = (slice(cr[0] - V[0].start, cr[1] - V[0].start), slice(cc[0] - V[1].start, cc[1] - V[1].start))
    dst = (slice(cr[0] - kr, cr[1] - kr), slice(cc[0] - kc, cc[1] - kc))
    bands = {"elevation": elev_f, "ground": ground_f, "slope": slope, "step": stp, "roughness": rough}
    bands.update({"height_above_ground": hag, "traversable": trav, "filled": filled})
    out = _tile_stack(core, T, {n: b[src] for n, b in bands.items()}, dst)
    if sink is None:
        np.save(bands_path(p.directory, tile), out)
    else:
        sink(tile, out)
    clock.lap("save")
    return {
        "lone": int(lone[src].sum()),
        "objects": int(objects[src].sum()),
        "objects_without_ground": int((np.isfinite(elev[src]) & ~np.isfinite(ground_[src])).sum()),
        "strays": int(core[CELL_BANDS.index("strays")].sum()) if core is not None else 0,
    }


def _tile_stack(core: np.ndarray | None, T: int, computed: dict[str, np.ndarray], dst: tuple[slice, slice]) -> np.ndarray:
    """The tile's BANDS x T x T output: the per-cell statistics of ``core`` (None: a tile
    without points) and the ``computed`` bands pasted at ``dst``."""
    out = np.full((len(BANDS), T, T), np.nan, dtype=np.float32)
    out[BANDS.index("count")] = 0.0
    if core is not None:
        for n in ("elevation_min", "elevation_max", "count", "stddev"):
            out[BANDS.index(n)] = core[CELL_BANDS.index(n)]
    out[BANDS.index("traversable")] = 0.0
    out[BANDS.index("filled")] = 0.0
    for n, band in computed.items():
        out[BANDS.index(n)][dst] = band
    return out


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


@dataclass
class BandsProduct:
    """Steps 2-3: the tiles with points, the tiles computed and their counts."""

    tiles_with_points: list[tuple[int, int]]
    tiles_computed: list[tuple[int, int]]
    lone: int = 0
    objects: int = 0
    objects_without_ground: int = 0
    strays: int = 0
