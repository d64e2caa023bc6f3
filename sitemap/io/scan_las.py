"""``.las`` / ``.laz`` scans through ``laspy`` (LAZ via lazrs).

Coordinates are the scaled float64 values. The per-point time is the extra
dimension ``time`` (seconds after the sweep time); LAS ``gps_time`` is not used
because its epoch differs between writers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.sweeps import RawCloud


def read_las(path: str | Path) -> RawCloud:
    """x, y, z (float64, scaled) and the extra dimension ``time`` if present."""
    import laspy

    path = Path(path)
    try:
        las = laspy.read(path)
        xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]).astype(np.float64)
        extra = set(las.point_format.extra_dimension_names)
        t = np.array(las["time"]) if "time" in extra else None
        intensity = np.array(las.intensity)
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror})", path) from exc
    except Exception as exc:  # LaspyException, lazrs errors, ValueError on truncated data
        raise SitemapError(f"corrupt LAS/LAZ file ({type(exc).__name__}: {exc})", path) from exc
    return RawCloud(xyz, t, "time" if t is not None else None, intensity)
