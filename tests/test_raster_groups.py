"""The bands' tile blocks: which tiles share one ground filter run on a wide grid.

Truth is block arithmetic on a grid of known extent: 2 x 2 tiles counted from the
grid's corner, each tile in exactly one block, each block's window the union of its
tiles' windows (tile + halo, clipped to the grid), whatever order the tiles come in.
"""

from __future__ import annotations

import random

from sitemap.machine import MachineProfile
from sitemap.raster.config import RasterConfig
from sitemap.raster.layout import MAX_WINDOW_CELLS, TileParams, abs_window, band_groups, choose_group, group_tiles, union

T, HALO = 512, 331


def _params(cells: tuple[int, int, int, int]) -> TileParams:
    return TileParams("unused", T, 1, HALO, 0.1, 1.0, RasterConfig(), MachineProfile(), cells, group_tiles(HALO, T))


def test_group_size_from_halo():
    assert group_tiles(331, 512) == 2  # 2 x 2 tiles: 2.7x their cells filtered instead of 5.3x
    assert group_tiles(100, 1024) == 1  # the halo is small against the tile: no grouping
    assert group_tiles(331, 128) == 6
    assert group_tiles(331, 16) == 42
    assert group_tiles(2000, 16) == 128  # capped at 2048 cells a side


def test_wide_grid_blocks():
    # A 156 m x 156 m grid at 0.1 m not aligned to the tiles: cells 1500..3069 span tiles 2..5.
    cells = (1500, 3069, -700, 869)
    p = _params(cells)
    tiles = [(ti, tj) for ti in range(cells[0] // T, cells[1] // T + 1) for tj in range(cells[2] // T, cells[3] // T + 1)]
    assert len(tiles) == 16
    groups = band_groups(tiles, p)
    assert sorted(t for g in groups for t in g) == sorted(tiles)  # each tile once
    assert len(groups) == 4
    t0 = (cells[0] // T, cells[2] // T)
    for g in groups:
        assert len({((ti - t0[0]) // 2, (tj - t0[1]) // 2) for ti, tj in g}) == 1  # one 2 x 2 block
    # Shuffled input: the same blocks (the grouping depends on the grid, not on the order).
    shuffled = tiles[:]
    random.Random(0).shuffle(shuffled)
    assert sorted(map(sorted, band_groups(shuffled, p))) == sorted(map(sorted, groups))
    # A tile's window: the tile plus the halo, clipped to the grid (exclusive upper ends).
    i_lo, i_hi, j_lo, j_hi = abs_window((2, -2), p)
    assert i_lo <= cells[0] and i_hi >= 3 * T + HALO
    assert j_lo <= cells[2] and j_hi >= -T + HALO


def test_small_grid_one_group():
    # A grid smaller than the halo: every tile's window is the whole grid, one run for all.
    cells = (0, 399, 0, 299)
    p = TileParams("unused", 128, 3, HALO, 0.1, 1.0, RasterConfig(tile_cells=128), MachineProfile(), cells, group_tiles(HALO, 128))
    tiles = [(ti, tj) for ti in range(4) for tj in range(3)]
    assert len(band_groups(tiles, p)) == 1


def _window_cells(groups, p):
    return [(w[1] - w[0]) * (w[3] - w[2]) for w in (union([abs_window(t, p) for t in g]) for g in groups)]


def test_wide_grid_filtered_once():
    # The 1570 x 1570-cell grid fits one window: one run over exactly its cells, not four
    # overlapping ones (the 2 x 2 blocks filter 5.0 M cells for its 2.46 M).
    cells = (1500, 3069, -700, 869)
    p = _params(cells)
    tiles = [(ti, tj) for ti in range(cells[0] // T, cells[1] // T + 1) for tj in range(cells[2] // T, cells[3] // T + 1)]
    g = choose_group(tiles, p)
    groups = band_groups(tiles, TileParams("unused", T, 1, HALO, 0.1, 1.0, RasterConfig(), MachineProfile(), cells, g))
    assert len(groups) == 1
    (n,) = _window_cells(groups, p)
    assert 1570**2 <= n < (1570 + 4) ** 2  # the grid, widened to the filter's 4-cell coarse blocks


def test_large_grid_windows_bounded():
    # 12 x 12 tiles (614 m at 0.1 m): several blocks, each window within the memory bound,
    # fewer cells filtered than tile by tile.
    cells = (0, 12 * T - 1, 0, 12 * T - 1)
    p = _params(cells)
    tiles = [(ti, tj) for ti in range(12) for tj in range(12)]
    g = choose_group(tiles, p)
    q = TileParams("unused", T, 1, HALO, 0.1, 1.0, RasterConfig(), MachineProfile(), cells, g)
    groups = band_groups(tiles, q)
    assert g > 1 and len(groups) > 1
    assert max(_window_cells(groups, q)) <= MAX_WINDOW_CELLS
    single = TileParams("unused", T, 1, HALO, 0.1, 1.0, RasterConfig(), MachineProfile(), cells, 1)
    assert sum(_window_cells(groups, q)) < sum(_window_cells(band_groups(tiles, single), single))
