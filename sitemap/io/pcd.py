"""PCL ``.pcd`` scans (ascii, binary, binary_compressed) through ``pypcd4``.

pypcd4 reads all three encodings, including the LZF-compressed column layout of
``binary_compressed``, and keeps extra fields (per-point time) that open3d drops.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.sweeps import RawCloud, pick_intensity_field, pick_time_field


def read_pcd(path: str | Path) -> RawCloud:
    """x, y, z (float64) and the per-point time column if the file has one."""
    from pypcd4 import PointCloud

    path = Path(path)
    try:
        with path.open("rb") as fp:
            pc = PointCloud.from_fileobj(fp)
        data = np.atleast_1d(pc.pc_data)  # numpy's loadtxt gives a 0-d array for one ascii point
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror})", path) from exc
    except Exception as exc:  # pypcd4 raises pydantic/ValueError/RuntimeError/lzf errors alike
        raise SitemapError(f"corrupt PCD file ({type(exc).__name__}: {exc})", path) from exc
    names = data.dtype.names or ()
    if not {"x", "y", "z"} <= set(names):
        raise SitemapError(f"PCD file has no x, y, z fields (fields: {', '.join(pc.fields)})", path)
    if len(data) != pc.metadata.points:
        raise SitemapError(f"truncated PCD file: {len(data)} of {pc.metadata.points} points", path)
    xyz = np.column_stack([data["x"], data["y"], data["z"]]).astype(np.float64)
    tf = pick_time_field(names)
    inf = pick_intensity_field(names)
    return RawCloud(xyz, np.array(data[tf]) if tf else None, tf, np.array(data[inf]) if inf else None)
