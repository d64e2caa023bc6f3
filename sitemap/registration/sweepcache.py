"""The first pass's sweeps, kept for the mapping pass in an anonymous temporary file.

The mapping pass needs every sweep again (deskewed with the final trajectory), but
decoding them again (LAZ decompression, bag deserialisation, cleaning) costs as much
as a third of the odometry's own reading. The first pass therefore appends each used
sweep's points, per-point times and intensities, as read, to one unlinked temporary file, and the
second pass reads them back with one ``pread`` each. The file lives in the page
cache and on disk, not in the process's memory, so memory still does not grow with
the number of sweeps (16 bytes a point on disk, 20 with intensities: 1 GB for 1,000 sweeps of 64k points).

Coordinates are stored as float32: they are sensor-frame coordinates within the
range limit (8 um spacing at 120 m), never absolute ones. Points farther than the
range limits (plus a margin, so KISS-ICP's own filter still decides) are not stored.
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from sitemap.errors import SitemapError
from sitemap.types import Sweep

_MARGIN_M = 0.01


@dataclass
class _Entry:
    offset: int
    n: int
    timed: bool
    time: float
    source: str
    lit: bool = False  # intensities stored after the times


class SweepCache:
    """Append-only store of sweeps by survey index; use as a context manager."""

    def __init__(self, min_range: float = 0.0, max_range: float = np.inf, directory: str | None = None) -> None:
        self._dir = directory or tempfile.gettempdir()
        self._file = tempfile.TemporaryFile(prefix="sitemap-sweeps-", dir=self._dir)
        self._fd = self._file.fileno()
        self._end = 0
        self._entries: dict[int, _Entry] = {}
        self._lo = max(min_range - _MARGIN_M, 0.0) ** 2
        self._hi = (max_range + _MARGIN_M) ** 2

    def __enter__(self) -> SweepCache:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def nbytes(self) -> int:
        return self._end

    def put(self, sweep: Sweep) -> None:
        """Store ``sweep`` (its points within the range limits, and their times)."""
        r2 = np.einsum("ij,ij->i", sweep.points, sweep.points)
        keep = (r2 >= self._lo) & (r2 <= self._hi)
        timed = sweep.times is not None and sweep.times.shape[0] == sweep.points.shape[0]
        pts = np.ascontiguousarray(sweep.points[keep], dtype=np.float32)
        data = [pts.tobytes()]
        if timed:
            data.append(np.ascontiguousarray(sweep.times[keep], dtype=np.float32).tobytes())
        lit = sweep.intensity is not None and sweep.intensity.shape[0] == sweep.points.shape[0]
        if lit:
            data.append(np.ascontiguousarray(sweep.intensity[keep], dtype=np.float32).tobytes())
        blob = b"".join(data)
        try:
            if os.pwrite(self._fd, blob, self._end) != len(blob):
                raise OSError(errno.ENOSPC, "short write")
        except OSError as exc:  # a full disk is the user's to fix, not a traceback
            raise SitemapError(
                f"cannot write the temporary sweep file ({exc.strerror or exc}); free space there, "
                "point TMPDIR elsewhere, or set register.mapping.cache_sweeps: false",
                self._dir,
            ) from exc
        self._entries[int(sweep.index)] = _Entry(self._end, int(pts.shape[0]), timed, float(sweep.time), sweep.source, lit)
        self._end += len(blob)

    def indices(self) -> list[int]:
        return sorted(self._entries)

    def get(self, index: int) -> Sweep:
        e = self._entries[index]
        size = e.n * (12 + 4 * e.timed + 4 * e.lit)
        buf = os.pread(self._fd, size, e.offset)
        if len(buf) != size:
            raise OSError(f"sweep cache truncated at sweep {index}")
        pts = np.frombuffer(buf, dtype=np.float32, count=3 * e.n).reshape(-1, 3).astype(np.float64)
        times = np.frombuffer(buf, dtype=np.float32, count=e.n, offset=12 * e.n).astype(np.float64) if e.timed else None
        lit = np.frombuffer(buf, dtype=np.float32, count=e.n, offset=(12 + 4 * e.timed) * e.n).copy() if e.lit else None
        return Sweep(time=e.time, points=pts, times=times, source=e.source, index=index, intensity=lit)

    def sweeps(self, indices: Iterable[int] | None = None) -> Iterator[Sweep]:
        """The stored sweeps (all, or those of ``indices`` that were stored), in index order."""
        wanted = self.indices() if indices is None else [i for i in indices if i in self._entries]
        for i in wanted:
            yield self.get(i)
