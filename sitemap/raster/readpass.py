"""Pass 1 of rasterize, in parallel: decode, reproject and bin the points into tile files.

The point range of the file is cut into parts; each part is read by one worker
(seeking in the LAZ chunk table), reprojected with that worker's own pyproj
Transformer and binned into its own per-tile files (``pts_<ti>_<tj>_<part>.bin``),
``chunk_points`` at a time, so no two workers append to one file and memory holds
one chunk per worker.

Why processes: lazrs keeps the GIL while it decompresses, so threads cannot overlap
decoding with reprojection and binning; separate processes run the whole chain on
every core. Locally the calling process reads parts in a thread while ``workers - 1``
spawned processes read the others (the calling process starts at once, so the
children's start-up is hidden); parts go to whoever is free. With a dask.distributed client the parts are tasks on its workers. Tiles are
sorted before they are reduced, so neither the split nor the completion order
changes the result.

This module imports only NumPy, pyproj and laspy, so worker processes start fast.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS

from sitemap.raster.approx import ApproxStats
from sitemap.raster.tiles import CellBounds, bin_points


@dataclass(frozen=True)
class ReadJob:
    """What a worker needs to read a part (small and picklable)."""

    path: str
    src_crs: CRS
    grid_crs: CRS
    resolution: float  # grid CRS units
    tile_cells: int
    chunk_points: int
    directory: str
    bounds: tuple[float, float, float, float] | None = None
    transform_tolerance: float = 0.0  # m; > 0: checked approximate transform (sitemap.raster.approx)


@dataclass
class ReadSummary:
    """The counts of one part, or of all of them merged."""

    read: int = 0
    non_finite: int = 0
    outside: int = 0
    height_out_of_range: int = 0
    points: int = 0
    z_min: float = float("inf")
    z_max: float = float("-inf")
    bounds: CellBounds | None = None
    tiles: dict[tuple[int, int], int] = field(default_factory=dict)  # points per tile
    chunks: int = 0
    parts: int = 0
    approx_points: int = 0  # points through the approximate transform
    approx_exact_points: int = 0  # of which transformed exactly (their cube failed its check)
    approx_cubes: int = 0
    approx_cubes_failed: int = 0
    approx_max_check_error: float = 0.0
    cpu_s: float = 0.0  # CPU seconds of the reading (each part on its own thread or process)

    _SUMS = (
        "read",
        "non_finite",
        "outside",
        "height_out_of_range",
        "points",
        "chunks",
        "parts",
        "approx_points",
        "approx_exact_points",
        "approx_cubes",
        "approx_cubes_failed",
        "cpu_s",
    )

    def merge(self, other: ReadSummary) -> None:
        for name in self._SUMS:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.approx_max_check_error = max(self.approx_max_check_error, other.approx_max_check_error)
        self.z_min, self.z_max = min(self.z_min, other.z_min), max(self.z_max, other.z_max)
        if other.bounds is not None:
            self.bounds = other.bounds.union(self.bounds)
        for t, n in other.tiles.items():
            self.tiles[t] = self.tiles.get(t, 0) + n


def part_file(directory: str | Path, tile: tuple[int, int], part: int) -> Path:
    return Path(directory) / f"pts_{tile[0]}_{tile[1]}_{part}.bin"


def tile_files(directory: str | Path, tile: tuple[int, int]) -> list[Path]:
    return sorted(Path(directory).glob(f"pts_{tile[0]}_{tile[1]}_*.bin"))


_REPROJECTORS: dict[tuple[str, str], Any] = {}


def read_part(job: ReadJob, part: int, start: int, stop: int, parallel_decode: bool = False) -> ReadSummary:
    """Read points [start, stop) of ``job.path`` into this part's tile files."""
    from sitemap.raster.reproject import Reprojector
    from sitemap.raster.source import xyz_reader

    key = (job.src_crs.to_wkt(), job.grid_crs.to_wkt(), job.transform_tolerance)
    reproject = _REPROJECTORS.get(key)
    if reproject is None:  # one per process (its Transformers are per thread)
        reproject = _REPROJECTORS[key] = Reprojector(job.src_crs, job.grid_crs, job.transform_tolerance)
    before = replace(reproject.approx_stats() or ApproxStats())
    # The parallel decoder's threads are this process's; a part read in a thread is that thread's.
    clock = time.process_time if parallel_decode else time.thread_time
    cpu0 = clock()
    out = ReadSummary(parts=1)
    handles: dict[tuple[int, int], Any] = {}
    try:
        with xyz_reader(job.path, parallel=parallel_decode) as reader:
            if start:
                reader.seek(start)
            pos = start
            while pos < stop:
                pts = reader.read_points(min(job.chunk_points, stop - pos))
                if len(pts) == 0:
                    break
                pos += len(pts)
                out.chunks += 1
                x = np.asarray(pts.x, dtype=np.float64)
                y = np.asarray(pts.y, dtype=np.float64)
                z = np.asarray(pts.z, dtype=np.float64)
                binned = bin_points(*reproject.in_place(x, y, z), job.resolution, job.tile_cells, job.bounds)
                out.read += binned.read
                out.non_finite += binned.non_finite
                out.outside += binned.outside
                out.height_out_of_range += binned.height_out_of_range
                for tile, keys in binned.tiles:
                    fh = handles.get(tile)
                    if fh is None:
                        fh = handles[tile] = open(part_file(job.directory, tile, part), "ab")
                    keys.tofile(fh)
                    out.tiles[tile] = out.tiles.get(tile, 0) + int(keys.size)
                    out.points += int(keys.size)
                out.z_min, out.z_max = min(out.z_min, binned.z_min), max(out.z_max, binned.z_max)
                if binned.bounds is not None:
                    out.bounds = binned.bounds.union(out.bounds)
    finally:
        for fh in handles.values():
            fh.close()
    after = reproject.approx_stats()
    if after is not None:
        out.approx_points = after.points - before.points
        out.approx_exact_points = after.exact_points - before.exact_points
        out.approx_cubes = after.cubes - before.cubes
        out.approx_cubes_failed = after.cubes_failed - before.cubes_failed
        out.approx_max_check_error = after.max_check_error
    out.cpu_s = clock() - cpu0
    return out


MIN_PART = 200_000  # points: below this, opening and seeking the file is not worth it


def split(point_count: int, workers: int, chunk_points: int) -> list[tuple[int, int]]:
    """Point ranges of the parts: 4 per worker (load balance on a shared machine, where
    a core may be busy with something else), none smaller than ``MIN_PART`` points or a
    chunk, whichever is less; one part when a single worker reads (it goes chunk by
    chunk anyway)."""
    if workers <= 1:
        n_parts = 1
    else:
        n_parts = max(1, min(4 * workers, point_count // max(1, min(MIN_PART, chunk_points))))
    edges = [point_count * k // n_parts for k in range(n_parts + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


_POOL: dict[str, Any] = {}


def _process_pool(n: int) -> ProcessPoolExecutor:
    """A pool of ``n`` worker processes, kept for later calls (tests, notebooks).

    Spawned, not forked: a forked child would inherit the caller's threads' locks, its
    PROJ database handles and lazrs' thread pool state. Like any spawn pool it needs
    the ``if __name__ == "__main__":`` guard in a calling script.
    """
    pool = _POOL.get("pool")
    if pool is None or _POOL.get("n") != n or getattr(pool, "_broken", False):
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
        pool = _POOL["pool"] = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
        _POOL["n"] = n
    return pool


def _ready() -> None:
    pass


def warm_up(workers: int, point_count: int, chunk_points: int) -> None:
    """Start the worker processes ``read_all`` will use now, so their start-up overlaps
    whatever the caller does before reading (header, CRS choice, directories)."""
    if workers > 1 and len(split(point_count, workers, chunk_points)) > 1:
        pool = _process_pool(workers - 1)
        for _ in range(workers - 1):
            pool.submit(_ready)


def read_all(job: ReadJob, point_count: int, workers: int = 1, client: Any = None, progress: Callable[[int], None] | None = None) -> ReadSummary:
    """Read the whole file into tile files; ``progress(points_read)`` after each part."""
    if client is not None:  # as many readers as the cluster has threads
        workers = max(workers, sum(client.nthreads().values()))
    parts = split(point_count, workers, job.chunk_points)
    total = ReadSummary()

    def done(s: ReadSummary) -> None:
        total.merge(s)
        if progress:
            progress(total.read)

    if client is not None:
        from distributed import as_completed

        futures = [client.submit(read_part, job, k, a, b, pure=False) for k, (a, b) in enumerate(parts)]
        for fut in as_completed(futures):
            done(fut.result())
        return total
    if workers <= 1 or len(parts) == 1:
        for k, (a, b) in enumerate(parts):
            done(read_part(job, k, a, b, parallel_decode=True))
        return total
    todo = list(enumerate(parts))
    procs = _process_pool(workers - 1)
    with ThreadPoolExecutor(max_workers=1) as local:
        running: dict[Future, str] = {}
        free = {"local": 1, "procs": workers - 1}
        while todo or running:
            for pool_name, pool in (("local", local), ("procs", procs)):
                while todo and free[pool_name] > 0:
                    k, (a, b) = todo.pop(0)
                    running[pool.submit(read_part, job, k, a, b)] = pool_name
                    free[pool_name] -= 1
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for fut in finished:
                free[running.pop(fut)] += 1
                done(fut.result())
    return total
