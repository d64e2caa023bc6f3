"""The tile layout of the band pass: what a tile task needs (:class:`TileParams`), the halo
a tile's bands depend on, the ground filter's window of a tile and the groups of tiles
that share one filter run.

Mosaic coordinates: a tile task loads its tile and ``ring`` tiles round it into one
array, column c <-> absolute cell i = (ti - ring) T + c and row q <-> j = (tj + ring) T
+ T - 1 - q (north up). Everything here depends on the grid and the config only,
never on the workers, so the bands are bit-identical for any worker count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from sitemap.machine import MachineProfile
from sitemap.raster import ground, traversability
from sitemap.raster.config import RasterConfig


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
    threads: int = 1  # threads inside one band task (scheduling only: the bands do not depend on it)


def halo_for(cfg: RasterConfig, machine: MachineProfile) -> int:
    res = cfg.resolution
    lim = machine.traversability
    nb = max(traversability.window_cells(lim.step_window, res), traversability.window_cells(lim.roughness_window, res)) // 2 + 1
    hole = int(math.floor(cfg.fill.max_hole / res + 1e-9)) + 2
    return ground.halo_cells(cfg.ground, res, cfg.tile_cells) + hole + nb


def cells_path(directory: str, tile: tuple[int, int]) -> Path:
    return Path(directory) / f"cells_{tile[0]}_{tile[1]}.npy"


def bands_path(directory: str, tile: tuple[int, int]) -> Path:
    return Path(directory) / f"bands_{tile[0]}_{tile[1]}.npy"


def clip(lo: int, hi: int, vlo: int, vhi: int) -> tuple[int, int]:
    return max(lo, vlo), max(min(hi, vhi), max(lo, vlo))


def ground_window(tile: tuple[int, int], p: TileParams) -> tuple[slice, slice]:
    """The window (rows, cols of the tile's mosaic) the ground filter of ``tile`` runs on:
    the tile plus its halo, clipped to the grid and widened to the coarse blocks."""
    T, r = p.tile_cells, p.ring
    size = (2 * r + 1) * T
    gb = p.cells
    # Grid extent in mosaic coordinates (column c <-> i = (ti - r) T + c; row q <-> j = (tj + r) T + T - 1 - q).
    vc0, vc1 = gb[0] - (tile[0] - r) * T, gb[1] - (tile[0] - r) * T + 1
    vr0, vr1 = (tile[1] + r) * T + T - 1 - gb[3], (tile[1] + r) * T + T - gb[2]
    k0, k1 = r * T, r * T + T
    rr = clip(k0 - p.halo, k1 + p.halo, max(0, vr0), min(size, vr1))
    cc = clip(k0 - p.halo, k1 + p.halo, max(0, vc0), min(size, vc1))
    # The ground filter's coarse blocks sit at multiples of ``block`` from the mosaic
    # origin (a tile corner); widening the window to them only adds empty cells.
    block = ground.windows(p.config.ground, p.config.resolution, T).block
    return tuple(slice(a // block * block, min(size, -(-b // block) * block)) for a, b in (rr, cc))  # type: ignore[return-value]


def group_tiles(halo: int, tile_cells: int) -> int:
    """Tiles a side that share one ground filter run. The filter's window is the tiles plus
    the halo on each side, so one tile alone (512 cells, a 331-cell halo) filters 5x its
    own cells; 2 x 2 tiles filter 2.7x theirs. Capped at ~2048 cells a side (memory)."""
    return max(1, min(math.ceil(2 * halo / tile_cells), max(1, 2048 // tile_cells)))


def abs_window(tile: tuple[int, int], p: TileParams) -> tuple[int, int, int, int]:
    """:func:`ground_window` in absolute cells: i_lo, i_hi (exclusive), j_lo, j_hi (exclusive)."""
    T, r = p.tile_cells, p.ring
    rows, cols = ground_window(tile, p)
    # Column c of t's mosaic is i = (ti - r) T + c, row q is j = (tj + r) T + T - 1 - q.
    top = (tile[1] + r) * T + T
    return cols.start + (tile[0] - r) * T, cols.stop + (tile[0] - r) * T, top - rows.stop, top - rows.start


def union(windows: list[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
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
        groups.setdefault(union([abs_window(t, p) for t in block]), []).extend(block)
    return [tuple(g) for g in groups.values()]


MAX_WINDOW_CELLS = 2048 * 2048  # cells of one ground filter window (~10 float64 arrays of it at once)


def choose_group(tiles: list[tuple[int, int]], p: TileParams) -> int:
    """The block size (tiles a side) whose ground filter windows hold the fewest cells in
    all, each window at most :data:`MAX_WINDOW_CELLS` (ties: the smaller block). On a
    grid that fits one window (156 m x 156 m at 0.1 m) that is one run over the grid
    instead of four whose halos overlap (5.0 M cells filtered for 2.5 M); on a larger grid
    the 2 x 2 blocks of :func:`group_tiles`. Depends on the grid and the config only."""
    best: tuple[int, int] | None = None
    for G in range(1, max(1, 2048 // p.tile_cells) + 1):
        q = replace(p, group=G)
        windows = [union([abs_window(t, q) for t in g]) for g in band_groups(tiles, q)]
        sizes = [(w[1] - w[0]) * (w[3] - w[2]) for w in windows]
        if G > 1 and max(sizes, default=0) > MAX_WINDOW_CELLS:
            continue
        if best is None or sum(sizes) < best[0]:
            best = (sum(sizes), G)
    return best[1] if best is not None else 1
