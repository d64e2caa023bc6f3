"""Map aggregation: registered sweeps -> one voxel-downsampled cloud in bounded memory.

Sweeps stream in, are buffered, and every ``chunk_points`` points the buffer is
merged into a running voxel map that keeps, per occupied voxel, the sum and count
of its points; the map is the voxel centroids. The grid is fixed to the local
frame's origin. (open3d's ``voxel_down_sample`` anchors its grid at each cloud's
own min bound and keeps no counts, so merging chunk by chunk with it would re-bin
earlier centroids and weight them wrongly; the running sums give the exact
centroid of every point that fell in a voxel.) Memory is the map itself (40
bytes a voxel) plus two chunks: a full chunk is merged in a background thread while
the next one fills (the merge is numpy sorting and searching, which release the GIL;
the caller's deskewing in KISS-ICP's C++ holds it, so the two overlap). Keys are
computed per sweep as it arrives (arrays that fit in the cache: the chunk-sized
arithmetic was memory-bound).

Per-point attributes (the return intensity and the GPS time) can ride along: their
sums are kept beside the coordinate sums, so each voxel gets their mean over its
points (8 bytes a voxel each).
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

_BITS = 21
_HALF = 1 << (_BITS - 1)


class VoxelMap:
    """Running voxel-centroid map in a local metric frame (float64 coordinates)."""

    def __init__(self, voxel: float, chunk_points: int = 2_000_000, background: bool = True, attributes: int = 0) -> None:
        self.voxel = float(voxel)
        self.attributes = int(attributes)  # number of per-point values averaged per voxel besides x, y, z
        self.chunk_points = int(chunk_points)
        self.background = background
        self._pending: Future | None = None
        self.keys = np.empty(0, np.int64)  # sorted
        # Sums axis by axis, 3 x N: merging writes whole 1-D columns (row-wise fancy indexing
        # of an N x 3 array was 5x slower, and every flush rewrites the whole map).
        self.sums = np.empty((3 + self.attributes, 0), np.float64)
        self.counts = np.empty(0, np.int64)
        self._buf: list[np.ndarray] = []
        self._keys: list[np.ndarray] = []
        self._nbuf = 0
        self._final = False

    def __len__(self) -> int:
        self.flush()
        return int(self.keys.shape[0])

    def add(self, points: np.ndarray, values: np.ndarray | None = None) -> None:
        """Add N x 3 points; ``values`` (N x ``attributes``) their per-point attributes."""
        if self._final:
            raise RuntimeError("VoxelMap.add after centroids()")
        if len(points):
            pts = np.asarray(points, dtype=np.float64)
            self._keys.append(self._key(pts))
            if self.attributes:
                vals = np.asarray(values, dtype=np.float64).reshape(len(pts), self.attributes)
                pts = np.column_stack([pts, vals])
            self._buf.append(pts)
            self._nbuf += len(pts)
        if self._nbuf >= self.chunk_points:
            self._merge_buffer(wait=not self.background)

    def _key(self, pts: np.ndarray) -> np.ndarray:
        idx = np.floor(pts / self.voxel)
        lo, hi = idx.min(), idx.max()
        if lo < -_HALF or hi >= _HALF:
            raise ValueError(f"point farther than {_HALF * self.voxel:.0f} m from the map origin")
        idx += _HALF
        k = idx.astype(np.int64)
        return (k[:, 0] << (2 * _BITS)) | (k[:, 1] << _BITS) | k[:, 2]

    def flush(self) -> None:
        """Merge everything added so far (waits for a background merge)."""
        self._merge_buffer(wait=True)

    def _merge_buffer(self, wait: bool) -> None:
        bufs, keys = self._buf, self._keys
        self._buf, self._keys, self._nbuf = [], [], 0
        if self._pending is not None:  # one merge at a time: each rewrites the map
            pending, self._pending = self._pending, None
            pending.result()  # re-raises the merge's error here
        if not bufs:
            return
        if wait:
            self._merge(bufs, keys)
            return
        pool = ThreadPoolExecutor(1, thread_name_prefix="voxelmap")
        self._pending = pool.submit(self._merge, bufs, keys)
        pool.shutdown(wait=False)

    def _merge(self, bufs: list[np.ndarray], keys_parts: list[np.ndarray]) -> None:
        pts = np.concatenate(bufs)
        keys = np.concatenate(keys_parts)
        del bufs[:], keys_parts[:]
        uk, inv = np.unique(keys, return_inverse=True)
        del keys
        sums = np.stack([np.bincount(inv, weights=pts[:, a], minlength=len(uk)) for a in range(pts.shape[1])])
        counts = np.bincount(inv, minlength=len(uk)).astype(np.int64)
        del pts, inv
        pos = np.searchsorted(self.keys, uk)
        found = np.zeros(len(uk), bool)
        if len(self.keys):
            found = self.keys[np.minimum(pos, len(self.keys) - 1)] == uk
        hit = pos[found]
        self.sums[:, hit] += sums[:, found]
        self.counts[hit] += counts[found]
        new = ~found
        if not new.any():
            return
        # Merge the new voxels into the sorted arrays: their slots in the merged order are
        # their insertion points shifted by the new voxels before them; the old voxels fill
        # the rest (one mask for all columns; np.insert would rebuild it for each).
        slots = pos[new] + np.arange(int(new.sum()))
        rest = np.ones(len(self.keys) + len(slots), bool)
        rest[slots] = False
        keys_out = np.empty(len(rest), np.int64)
        keys_out[slots], keys_out[rest] = uk[new], self.keys
        self.keys = keys_out
        counts_out = np.empty(len(rest), np.int64)
        counts_out[slots], counts_out[rest] = counts[new], self.counts
        self.counts = counts_out
        sums_out = np.empty((self.sums.shape[0], len(rest)), np.float64)
        for a in range(self.sums.shape[0]):
            sums_out[a, slots], sums_out[a, rest] = sums[a, new], self.sums[a]
        self.sums = sums_out

    def cells(self, grid_m: float) -> np.ndarray:
        """Each voxel's cell index in a coarser grid of ``grid_m`` (an integer multiple of the voxel: from the keys)."""
        self.flush()
        f = grid_m / self.voxel
        if abs(f - round(f)) > 1e-9 or round(f) < 1:
            return grid_index(self.centroids() if self._final else self.sums[:3].T / self.counts[:, None], grid_m)
        f = int(round(f))
        mask = (1 << _BITS) - 1
        k = self.keys
        # floor(floor(x / voxel) / f) == floor(x / (f * voxel)) for an integer f: the cells of
        # the coarse grid (anchored at the map origin like the voxels) come exactly from the keys.
        ix, iy, iz = (((v - _HALF) // f) + _HALF for v in (k >> (2 * _BITS), (k >> _BITS) & mask, k & mask))
        return group_index((ix << (2 * _BITS)) | (iy << _BITS) | iz)

    def centroids(self) -> np.ndarray:
        """The voxel centroids (N x 3 view, in key order); ends the map (computed in place of the sums)."""
        self.flush()
        if not self._final:
            self.sums /= self.counts  # in place: the sums are not needed after this
            self._final = True
        return self.sums[:3].T

    def means(self) -> np.ndarray:
        """The attributes' voxel means (``attributes`` x N, in key order); ends the map like :meth:`centroids`."""
        self.centroids()
        return self.sums[3:]


def group_index(keys: np.ndarray) -> np.ndarray:
    """Index of each key's group among the distinct keys (``np.unique``'s inverse, in first-seen-sorted order).

    A stable sort: keys built from a sorted voxel map come in long sorted runs, which
    timsort merges in close to linear time (``np.unique``'s quicksort does not see them).
    """
    order = np.argsort(keys, kind="stable")
    s = keys[order]
    first = np.empty(len(s), bool)
    first[:1] = True
    np.not_equal(s[1:], s[:-1], out=first[1:])
    inv = np.empty(len(s), np.int64)
    inv[order] = np.cumsum(first) - 1
    return inv


def grid_index(points: np.ndarray, grid_m: float) -> np.ndarray:
    """Cell index of each point in a ``grid_m`` grid (for points not from a VoxelMap)."""
    lo = np.floor(points.min(axis=0) / grid_m)
    span = (np.floor(points.max(axis=0) / grid_m) - lo + 1).astype(np.int64)
    key = np.zeros(len(points), np.int64)
    for a in range(3):  # axis by axis: no N x 3 integer array (this runs on the whole map)
        key *= span[a]
        key += (np.floor(points[:, a] / grid_m) - lo[a]).astype(np.int64)
    return group_index(key)


def remove_outliers(
    points: np.ndarray,
    neighbors: int,
    std_ratio: float,
    grid_m: float | None = None,
    weights: np.ndarray | None = None,
    cells: np.ndarray | None = None,
) -> np.ndarray:
    """open3d statistical outlier removal; returns the kept-point mask.

    ``grid_m`` (or ``cells``, each point's cell index, e.g. from :meth:`VoxelMap.cells`):
    run it on the centroids of a coarser grid instead (weighted by ``weights``, e.g. the
    voxels' point counts) and drop the points of the cells it drops. open3d's cost is its
    k-d tree over all points (it hardly depends on ``neighbors``); at twice the map voxel
    there are about half as many cells, and a point isolated at the map's scale is
    isolated at that one too.
    """
    import open3d as o3d

    keep = np.ones(len(points), bool)
    if neighbors <= 1 or len(points) <= neighbors:
        return keep
    inv = cells
    if inv is None and grid_m is not None:
        inv = grid_index(points, grid_m)
    if inv is not None:
        w = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=np.float64)
        n = np.bincount(inv, weights=w)
        centroids = np.empty((len(n), 3))
        for a in range(3):
            centroids[:, a] = np.bincount(inv, weights=w * points[:, a], minlength=len(n)) / n
        if len(centroids) <= neighbors:
            return keep
    else:
        centroids = np.ascontiguousarray(points, dtype=np.float64)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(centroids))
    _, idx = pc.remove_statistical_outlier(nb_neighbors=neighbors, std_ratio=std_ratio)
    kept = np.zeros(len(centroids), bool)
    kept[np.asarray(idx, dtype=np.int64)] = True
    return kept if inv is None else kept[inv]
