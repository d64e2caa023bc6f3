"""Spatial tiles spilled to disk: the out-of-core half of the gridding.

Cells are indexed absolutely, ``i = floor(x / res)`` east and ``j = floor(y / res)``
north, so a cell's index (and the tile it falls in) depends only on the point and
the resolution, never on the cloud's extent, the chunking or the worker count.
Tiles are squares of ``T`` cells, tile ``(ti, tj) = (i // T, j // T)``.

Each point is stored as one int64 *key*: its cell within the tile in the high bits
and its height in steps of 1e-6 height units (1 um, a thousandth of the LAS 1 mm
scale) in the low 40 bits. Sorting the keys of a tile orders its points by (cell,
height) in one integer sort, with ties only between identical values, so every
reduction on the sorted keys is independent of the order the points came in. One
append-only binary file per tile (8 bytes a point) keeps memory at one chunk
whatever the cloud size (the files are written by :mod:`sitemap.raster.readpass`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

Z_STEPS = 1_000_000  # height steps per height unit
Z_BITS = 40
Z_BIAS = 1 << (Z_BITS - 1)  # heights within +-549 755 units (km-scale margin on Earth)
Z_MASK = (1 << Z_BITS) - 1
MAX_TILE_CELLS = 2896  # T*T < 2**23 keeps the cell in the remaining bits of an int64


def quantize_heights(z: np.ndarray) -> np.ndarray:
    """Heights as int64 steps of 1/Z_STEPS (round half to even)."""
    return np.rint(z * Z_STEPS).astype(np.int64)


def encode(cell: np.ndarray, zq: np.ndarray) -> np.ndarray:
    return (cell.astype(np.int64) << Z_BITS) | (zq + Z_BIAS)


def decode(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cell within the tile, height steps) of keys."""
    return keys >> Z_BITS, (keys & Z_MASK) - Z_BIAS


@dataclass
class CellBounds:
    """Inclusive absolute cell index ranges of the points seen (or requested)."""

    i_min: int
    i_max: int
    j_min: int
    j_max: int

    def union(self, other: CellBounds | None) -> CellBounds:
        if other is None:
            return self
        return CellBounds(min(self.i_min, other.i_min), max(self.i_max, other.i_max), min(self.j_min, other.j_min), max(self.j_max, other.j_max))


@dataclass
class BinnedChunk:
    """One chunk's points as keys grouped by tile, plus what the report counts."""

    tiles: list[tuple[tuple[int, int], np.ndarray]] = field(default_factory=list)
    read: int = 0
    non_finite: int = 0
    outside: int = 0
    height_out_of_range: int = 0
    z_min: float = float("inf")
    z_max: float = float("-inf")
    bounds: CellBounds | None = None

    @property
    def points(self) -> int:
        return sum(int(k.size) for _, k in self.tiles)


def bin_points(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, resolution: float, tile_cells: int, bounds: tuple[float, float, float, float] | None = None
) -> BinnedChunk:
    """Keys of the points (grid CRS coordinates) grouped by tile. Pure: safe in a thread pool."""
    out = BinnedChunk(read=int(x.size))
    zq = None
    if bounds is None and x.size and np.isfinite(x.sum() + y.sum() + z.sum()):  # the usual case: no masks to build
        zq = quantize_heights(z)
        if not (zq.min() > -Z_BIAS and zq.max() < Z_BIAS):
            zq = None
    if zq is None:
        ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        out.non_finite = int(x.size - np.count_nonzero(ok))
        if bounds is not None:
            xmin, ymin, xmax, ymax = bounds
            inside = ok & (x >= xmin) & (x < xmax) & (y >= ymin) & (y < ymax)
            out.outside = int(np.count_nonzero(ok) - np.count_nonzero(inside))
            ok = inside
        zq = quantize_heights(np.where(ok, z, 0.0))
        in_range = np.abs(zq) < Z_BIAS
        out.height_out_of_range = int(np.count_nonzero(ok & ~in_range))
        ok &= in_range
        if not ok.all():
            x, y, z, zq = x[ok], y[ok], z[ok], zq[ok]
    if x.size == 0:
        return out
    T = tile_cells
    i = np.floor(x / resolution).astype(np.int64)
    j = np.floor(y / resolution).astype(np.int64)
    ti, im = np.divmod(i, T)
    tj, jm = np.divmod(j, T)
    local = (T - 1 - jm) * T + im  # row-major, row 0 = north edge
    keys = encode(local, zq)
    t0i, t0j = int(ti.min()), int(tj.min())
    nj = int(tj.max()) - t0j + 1
    code = (ti - t0i) * nj + (tj - t0j)
    n_codes = int(code.max()) + 1
    if n_codes == 1:
        out.tiles.append(((t0i, t0j), keys))
    else:
        # Group by tile: a stable sort of a small integer is a radix sort in NumPy.
        order = np.argsort(code.astype(np.int16 if n_codes < 2**15 else np.int64), kind="stable")
        counts = np.bincount(code, minlength=n_codes)
        keys = keys[order]
        start = 0
        for c in np.flatnonzero(counts):
            n = int(counts[c])
            out.tiles.append(((t0i + int(c) // nj, t0j + int(c) % nj), keys[start : start + n]))
            start += n
    out.z_min, out.z_max = float(z.min()), float(z.max())
    out.bounds = CellBounds(int(i.min()), int(i.max()), int(j.min()), int(j.max()))
    return out


def load_tile(paths: list[Path]) -> np.ndarray:
    """The keys of a tile from its files (one per reading part), sorted (by cell, then height)."""
    sizes = [p.stat().st_size // 8 for p in paths if p.exists()]
    keys = np.empty(sum(sizes), dtype=np.int64)
    at = 0
    for p in paths:
        if p.exists():
            n = p.stat().st_size // 8
            with open(p, "rb") as fh:
                fh.readinto(memoryview(keys[at : at + n]).cast("B"))  # straight into place: no concatenated copy
            at += n
    keys.sort()
    return keys


def _read_keys(paths: list[Path], step: int):
    """The keys of ``paths`` in arrays of at most ``step`` (file order)."""
    for p in paths:
        if not p.exists():
            continue
        with open(p, "rb") as fh:
            while True:
                a = np.fromfile(fh, dtype=np.int64, count=step)
                if a.size == 0:
                    break
                yield a


def tile_bands(paths: list[Path], tile_cells: int, max_keys: int, scratch: Path):
    """The sorted keys of a tile, in bands of whole cell rows of about ``max_keys`` keys.

    A tile within ``max_keys`` comes back whole (:func:`load_tile`). A denser one (a
    terrestrial scan, a cloud not thinned by the map's voxels: 8 bytes a point, and the
    sort needs as much again) is split without ever holding it: one pass counts the
    points of each row, the rows are cut into bands by their cumulative counts, a second
    pass appends each key to its band's file in ``scratch``, and the bands are sorted
    and yielded one at a time (a band is at least one row; memory is the densest band).
    A cell's points all fall in one band, so the per-cell results do not change.
    """
    sizes = sum(p.stat().st_size // 8 for p in paths if p.exists())
    if sizes <= max_keys:
        yield load_tile(paths)
        return
    T = tile_cells
    step = max(1, max_keys // 2)
    rows = np.zeros(T, dtype=np.int64)
    for a in _read_keys(paths, step):
        rows += np.bincount((a >> Z_BITS) // T, minlength=T)
    # band of each row: cut where the cumulative count passes the next multiple of max_keys
    band_of_row = np.zeros(T, dtype=np.int64)
    acc, band = 0, 0
    for r in range(T):
        if acc and acc + rows[r] > max_keys:
            band, acc = band + 1, 0
        band_of_row[r] = band
        acc += int(rows[r])
    n_bands = band + 1
    scratch.mkdir(parents=True, exist_ok=True)
    files = [scratch / f"band_{b}.bin" for b in range(n_bands)]
    handles = [open(f, "wb") for f in files]
    try:
        for a in _read_keys(paths, step):
            b = band_of_row[(a >> Z_BITS) // T]
            order = np.argsort(b, kind="stable")  # small integers: a radix sort
            counts = np.bincount(b, minlength=n_bands)
            a = a[order]
            start = 0
            for k in np.flatnonzero(counts):
                a[start : start + counts[k]].tofile(handles[k])
                start += int(counts[k])
    finally:
        for fh in handles:
            fh.close()
    for f in files:
        keys = np.fromfile(f, dtype=np.int64)
        f.unlink()
        keys.sort()
        yield keys


def cell_slices(keys: np.ndarray, step: int):
    """Consecutive slices of the sorted ``keys`` of about ``step`` keys that never split a cell."""
    n, start = keys.size, 0
    while start < n:
        stop = min(n, start + max(1, step))
        if stop < n:
            cell = int(keys[stop]) >> Z_BITS
            cut = int(np.searchsorted(keys, cell << Z_BITS, "left"))  # first key of that cell
            stop = cut if cut > start else int(np.searchsorted(keys, (cell + 1) << Z_BITS, "left"))
        yield slice(start, stop)
        start = stop
