"""Per-cell statistics of one tile's points (the point-level half of the gridding).

The points arrive as sorted int64 keys (cell, height steps; :mod:`sitemap.raster.tiles`),
so every reduction runs on points ordered by (cell, z) and its result depends on the
set of points in a cell, not on the order they arrived in: the same cloud gives
bit-identical cells whatever the chunking or the number of workers. Clustering and
the band thresholds are integer comparisons on the height steps; sums are float64
in the sorted order.
"""

from __future__ import annotations

import numpy as np

from sitemap.raster.config import TopSurfaceConfig
from sitemap.raster.tiles import Z_STEPS, decode, encode

# Stage-A bands, in the order they are stacked on disk.
CELL_BANDS = ("count", "elevation_min", "elevation_max", "mean", "stddev", "elevation", "low", "strays", "sparse")


def _steps(length: float, unit_m: float) -> int:
    return int(round(length / unit_m * Z_STEPS))


def empty_statistics(n_cells: int) -> np.ndarray:
    """The stack of a tile without points: NaN, 0 for the counts."""
    out = np.full((len(CELL_BANDS), n_cells), np.nan)
    out[CELL_BANDS.index("count")] = 0.0
    out[CELL_BANDS.index("strays")] = 0.0
    return out


def cell_statistics(keys: np.ndarray, n_cells: int, cfg: TopSurfaceConfig, unit_m: float = 1.0, out: np.ndarray | None = None) -> np.ndarray:
    """Reduce sorted keys to ``len(CELL_BANDS)`` x ``n_cells`` float64 (into ``out`` if
    given: only the cells of ``keys`` are written, so a tile can be reduced slice by
    slice as long as no cell is split between slices).

    - ``count``, ``elevation_min/max``, ``mean``, ``stddev``: over the cell's non-stray points.
    - ``elevation``: top surface (see :class:`TopSurfaceConfig`).
    - ``low``: the same estimate on the lowest non-stray cluster (its bottom band when
      it is a face), the ground candidate that the morphological filter works on
      (ground seen beside a pole or under a fence panel is kept even when the cell's
      top is the object).
    - ``strays``: points dropped as isolated.
    - ``sparse``: 1 where no cluster reaches ``min_cluster_points``: the cell cannot
      judge its own points and keeps them all; the band pass judges it against its
      neighbours (:func:`sitemap.raster.tasks.lone_cells`).
    Cells without points are NaN (0 for the counts). ``unit_m``: metres per height unit.
    """
    if out is None:
        out = empty_statistics(n_cells)
    if keys.size == 0:
        return out
    gap, band, extent = _steps(cfg.gap, unit_m), _steps(cfg.band, unit_m), _steps(cfg.surface_extent, unit_m)
    c, zq = decode(keys)
    zs = zq / Z_STEPS
    n = zs.size
    new_cell = np.empty(n, dtype=bool)
    new_cell[0] = True
    np.not_equal(c[1:], c[:-1], out=new_cell[1:])

    # Vertical clusters: break at a new cell or a gap larger than ``gap``.
    brk = new_cell.copy()
    brk[1:] |= np.diff(zq) > gap
    cl_start = np.flatnonzero(brk)
    cl_end = np.r_[cl_start[1:], n]
    cl_big = (cl_end - cl_start) >= cfg.min_cluster_points
    cell_first_cl = np.flatnonzero(new_cell[cl_start])  # index of the first cluster of each cell
    cells = c[cl_start[cell_first_cl]]
    # A cell with no big cluster keeps all of its clusters (sparse cell, judged later).
    sparse = ~np.logical_or.reduceat(cl_big, cell_first_cl)
    n_cl_per_cell = np.diff(np.r_[cell_first_cl, cl_start.size])
    cl_valid = cl_big | np.repeat(sparse, n_cl_per_cell)
    out[CELL_BANDS.index("sparse"), cells] = sparse.astype(np.float64)

    ncl = cl_start.size
    idx = np.arange(ncl)
    top_cl = np.maximum.reduceat(np.where(cl_valid, idx, -1), cell_first_cl)
    low_cl = np.minimum.reduceat(np.where(cl_valid, idx, ncl), cell_first_cl)
    has = top_cl >= 0
    cells_v = cells[has]
    top_cl, low_cl = top_cl[has], low_cl[has]

    # Non-stray points and their per-cell moments, in sorted order.
    keep = np.repeat(cl_valid, cl_end - cl_start)
    if not keep.all():
        out[CELL_BANDS.index("strays"), cells] = np.bincount(np.searchsorted(cells, c[~keep]), minlength=cells.size)
    ck, zk = c[keep], zs[keep]
    if zk.size:
        ks = np.flatnonzero(np.r_[True, ck[1:] != ck[:-1]])
        ke = np.r_[ks[1:], zk.size]
        cnt = (ke - ks).astype(np.float64)
        mean = np.add.reduceat(zk, ks) / cnt
        var = np.add.reduceat((zk - np.repeat(mean, ke - ks)) ** 2, ks) / cnt
        ucell = ck[ks]
        out[CELL_BANDS.index("count"), ucell] = cnt
        out[CELL_BANDS.index("elevation_min"), ucell] = zk[ks]
        out[CELL_BANDS.index("elevation_max"), ucell] = zk[ke - 1]
        out[CELL_BANDS.index("mean"), ucell] = mean
        out[CELL_BANDS.index("stddev"), ucell] = np.sqrt(var)

    # Top surface: median of the top cluster if it is a surface, else of its top band.
    # Segment counts by one searchsorted on the keys (cell, height) for all cells at once.
    t_start, t_end = cl_start[top_cl], cl_end[top_cl]
    t_max = zq[t_end - 1]
    face = (t_max - zq[t_start]) > extent
    in_band = t_end - np.clip(np.searchsorted(keys, encode(cells_v, t_max - band), "left"), t_start, t_end)
    m = np.where(face, in_band, t_end - t_start)
    lo = t_end - m
    out[CELL_BANDS.index("elevation"), cells_v] = 0.5 * (zs[lo + (m - 1) // 2] + zs[lo + m // 2])

    # Ground candidate: the same on the lowest cluster, its bottom band if it is a face.
    b_start, b_end = cl_start[low_cl], cl_end[low_cl]
    b_min = zq[b_start]
    face = (zq[b_end - 1] - b_min) > extent
    in_band = np.clip(np.searchsorted(keys, encode(cells_v, b_min + band), "right"), b_start, b_end) - b_start
    m2 = np.where(face, in_band, b_end - b_start)
    out[CELL_BANDS.index("low"), cells_v] = 0.5 * (zs[b_start + (m2 - 1) // 2] + zs[b_start + m2 // 2])
    return out
