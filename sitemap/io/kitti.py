"""KITTI velodyne ``.bin`` scans: float32 records of x, y, z, intensity, no per-point time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.sweeps import RawCloud

_RECORD = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")])


def read_kitti(path: str | Path) -> RawCloud:
    """x, y, z (float64) of a KITTI ``.bin`` file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror})", path) from exc
    if len(raw) % _RECORD.itemsize:
        raise SitemapError(
            f"corrupt KITTI .bin file: {len(raw)} bytes is not a multiple of {_RECORD.itemsize} (x, y, z, intensity float32)",
            path,
        )
    rec = np.frombuffer(raw, dtype=_RECORD)
    return RawCloud(np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(np.float64), intensity=np.array(rec["intensity"]))


def write_kitti(path: str | Path, xyz: np.ndarray, intensity: np.ndarray | None = None) -> None:
    """Write a KITTI ``.bin`` (atomically)."""
    from sitemap.io.atomic import write_bytes_atomic

    xyz = np.asarray(xyz)
    rec = np.zeros(len(xyz), dtype=_RECORD)
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if intensity is not None:
        rec["intensity"] = intensity
    write_bytes_atomic(path, rec.tobytes())
