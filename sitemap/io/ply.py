"""``.ply`` scans (ascii, binary little and big endian) through ``plyfile``.

plyfile keeps every vertex property, so the per-point time survives (open3d's
reader drops unknown properties).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.sweeps import RawCloud, pick_intensity_field, pick_time_field


def read_ply(path: str | Path) -> RawCloud:
    """x, y, z (float64) of the ``vertex`` element and its per-point time if present."""
    from plyfile import PlyData

    path = Path(path)
    try:
        with path.open("rb") as fp:
            ply = PlyData.read(fp, mmap=False)
            vertex = ply["vertex"].data
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror})", path) from exc
    except KeyError as exc:
        raise SitemapError("PLY file has no vertex element", path) from exc
    except Exception as exc:  # PlyParseError, ValueError, struct errors on truncation
        raise SitemapError(f"corrupt PLY file ({type(exc).__name__}: {exc})", path) from exc
    names = vertex.dtype.names or ()
    if not {"x", "y", "z"} <= set(names):
        raise SitemapError(f"PLY vertex has no x, y, z properties (properties: {', '.join(names)})", path)
    xyz = np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(np.float64)
    tf = pick_time_field(names)
    inf = pick_intensity_field(names)
    return RawCloud(xyz, np.array(vertex[tf]) if tf else None, tf, np.array(vertex[inf]) if inf else None)
