"""``map.laz``: the registered cloud, LAS 1.4, ECEF coordinates (EPSG:4978).

Point format 6; coordinates stored as integers with a 0.001 m scale about an
offset near the cloud's centre: at ECEF magnitudes (6.4e6 m) millimetre integers
would overflow int32 without it. The CRS is a WKT VLR (``LASF_Projection``,
record 2112) written by laspy's ``add_crs``, with the global-encoding WKT bit
set, as LAS 1.4 requires for point formats 6-10. The WKT is WKT1 (GDAL flavour),
the dialect every LAS tool (PDAL/GDAL, LAStools, CloudCompare) parses.

Each point is a voxel of the registered sweeps; it keeps their mean return
``intensity`` (LAS's unsigned 16-bit scale; 0 where no sweep had intensities) and
their mean ``gps_time`` (seconds on the GPS receiver's clock, the time column of
gps.csv; the header's global encoding leaves the adjusted-standard-GPS-time bit
clear, since that clock's epoch is the receiver's).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pyproj import CRS
from pyproj.enums import WktVersion

from sitemap.errors import SitemapError
from sitemap.io.atomic import atomic_path

SCALE_M = 0.001
POINT_FORMAT = 6
WRITE_CHUNK = 1_000_000


@dataclass
class MapCloud:
    xyz: np.ndarray
    """N x 3 float64 in ``crs``."""
    crs: CRS | None
    gps_time: np.ndarray | None = None
    intensity: np.ndarray | None = None
    """N uint16 (LAS scale), if the file has the dimension."""


def write_map_laz(
    path: str | Path, xyz: np.ndarray, crs: CRS | str = "EPSG:4978", gps_time: np.ndarray | None = None, intensity: np.ndarray | None = None
) -> None:
    """Write ``xyz`` (N x 3 float64, in ``crs``) atomically as LAS 1.4 / LAZ, with per-point
    ``gps_time`` (s) and ``intensity`` (0..65535; NaN -> 0, rounded) when given."""
    import laspy
    from laspy.vlrs.known import WktCoordinateSystemVlr

    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(xyz)):
        raise ValueError("map coordinates must be finite")
    crs = CRS.from_user_input(crs)
    header = laspy.LasHeader(point_format=POINT_FORMAT, version="1.4")
    header.scales = np.full(3, SCALE_M)
    # Whole metres near the centre keep the millimetre integers well inside int32.
    header.offsets = np.floor(xyz.mean(axis=0)) if len(xyz) else np.zeros(3)
    header.add_crs(crs)
    for vlr in header.vlrs:
        if isinstance(vlr, WktCoordinateSystemVlr):
            vlr.string = crs.to_wkt(WktVersion.WKT1_GDAL)
    header.generating_software = "sitemap register"
    if gps_time is not None:
        gps_time = np.nan_to_num(np.asarray(gps_time, dtype=np.float64).reshape(-1), nan=0.0)
    if intensity is not None:
        intensity = np.round(np.clip(np.nan_to_num(np.asarray(intensity, dtype=np.float64).reshape(-1), nan=0.0), 0, 65535)).astype(np.uint16)
    with atomic_path(path, suffix=".laz") as tmp:
        # Chunk by chunk: a whole-map LasData (30 bytes a point plus scaling temporaries)
        # beside the float64 map was the stage's memory peak on large surveys.
        with laspy.open(str(tmp), mode="w", header=header, do_compress=Path(path).suffix.lower() == ".laz") as writer:
            for a in range(0, len(xyz), WRITE_CHUNK):
                b = min(a + WRITE_CHUNK, len(xyz))
                rec = laspy.ScaleAwarePointRecord.zeros(b - a, header=header)
                rec.x, rec.y, rec.z = xyz[a:b, 0], xyz[a:b, 1], xyz[a:b, 2]
                if gps_time is not None:
                    rec.gps_time = gps_time[a:b]
                if intensity is not None:
                    rec.intensity = intensity[a:b]
                writer.write_points(rec)


def read_map_laz(path: str | Path) -> MapCloud:
    """Read a LAS/LAZ cloud with its CRS (None if it has none)."""
    import laspy

    path = Path(path)
    if not path.is_file():
        raise SitemapError("file not found", path)
    try:
        las = laspy.read(str(path))
    except Exception as exc:  # laspy raises several types for corrupt input
        raise SitemapError(f"not a readable LAS/LAZ file ({exc})", path) from exc
    try:
        crs = las.header.parse_crs()
    except Exception as exc:
        raise SitemapError(f"unreadable CRS VLR ({exc})", path) from exc
    xyz = np.column_stack([np.asarray(las.x, dtype=np.float64), np.asarray(las.y, dtype=np.float64), np.asarray(las.z, dtype=np.float64)])
    names = set(las.point_format.dimension_names)
    gps_time = np.asarray(las.gps_time, dtype=np.float64) if "gps_time" in names else None
    intensity = np.asarray(las.intensity, dtype=np.uint16) if "intensity" in names else None
    return MapCloud(xyz=xyz, crs=crs, gps_time=gps_time, intensity=intensity)
