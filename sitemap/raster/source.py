"""Point-cloud input: open a LAS/LAZ, find its CRS and units, choose the grid CRS,
and stream the points in chunks reprojected to it.

CRS records: LAS 1.4 files flag in the header (global encoding bit 4) that the WKT
record is authoritative; older files carry GeoTIFF keys. When a file has both and
they disagree, the authoritative one wins (WKT if the bit is set, else GeoTIFF) and
the disagreement is reported. Coordinates are read as the header's scaled float64.

Vertical units: a 2-D projected CRS says nothing about heights; LAS practice (and
the tiles we test on) store z in the horizontal unit, so z is taken in that unit.
Geocentric and geographic-3D input is transformed with the 3-D version of the grid
CRS, which makes z the ellipsoidal height.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from sitemap.errors import SitemapError


@dataclass(frozen=True)
class Units:
    """Metres per unit of the horizontal axes and of heights."""

    horizontal_name: str
    horizontal_m: float
    vertical_name: str
    vertical_m: float

    @property
    def is_metric(self) -> bool:
        return self.horizontal_m == 1.0 and self.vertical_m == 1.0


@dataclass
class CloudSource:
    path: Path
    point_count: int
    version: str
    point_format: int
    mins: np.ndarray
    maxs: np.ndarray
    crs: CRS | None
    crs_record: str  # which record the CRS came from
    notes: list[str] = field(default_factory=list)


def parse_user_crs(text: str, param: str = "crs") -> CRS:
    try:
        return CRS.from_user_input(text.strip())
    except (CRSError, TypeError, ValueError) as exc:
        raise SitemapError(f"{param}: not a CRS that PROJ knows ({str(exc).splitlines()[0]})", param=param) from None


def open_cloud(path: str | Path) -> CloudSource:
    """Read the header and CRS records of a LAS/LAZ file (no points yet)."""
    import laspy
    from laspy.vlrs.known import GeoKeyDirectoryVlr, WktCoordinateSystemVlr

    path = Path(path)
    if not path.exists():
        raise SitemapError("file not found", path)
    try:
        with laspy.open(path) as reader:
            header = reader.header
    except (laspy.errors.LaspyException, OSError, ValueError) as exc:
        raise SitemapError(f"not a readable LAS/LAZ file ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})", path) from None
    records = list(header.vlrs) + list(header.evlrs or [])
    parsed: dict[str, CRS] = {}
    notes: list[str] = []
    for rec in records:
        kind = "wkt" if isinstance(rec, WktCoordinateSystemVlr) else "geotiff" if isinstance(rec, GeoKeyDirectoryVlr) else None
        if kind is None or kind in parsed:
            continue
        try:
            crs = rec.parse_crs()
        except Exception as exc:  # a malformed record is reported, the other may still serve
            notes.append(f"{kind} CRS record unreadable ({type(exc).__name__})")
            continue
        if crs is not None:
            parsed[kind] = crs
    wkt_flag = bool(getattr(header.global_encoding, "wkt", False))
    if not parsed:
        crs, record = None, "none"
    elif len(parsed) == 1:
        record = next(iter(parsed))
        crs = parsed[record]
    else:
        record = "wkt" if wkt_flag or header.version.minor >= 4 else "geotiff"
        crs = parsed[record]
        other = parsed["geotiff" if record == "wkt" else "wkt"]
        if _same_crs(crs, other):
            record = f"{record} (wkt and geotiff agree)"
        else:
            notes.append(
                f"wkt record says '{parsed['wkt'].name}', geotiff record says '{parsed['geotiff'].name}': "
                f"using {record} ({'header WKT flag set' if wkt_flag else 'LAS ' + str(header.version)})"
            )
    return CloudSource(
        path=path,
        point_count=int(header.point_count),
        version=str(header.version),
        point_format=int(header.point_format.id),
        mins=np.asarray(header.mins, dtype=np.float64),
        maxs=np.asarray(header.maxs, dtype=np.float64),
        crs=crs,
        crs_record=record,
        notes=notes,
    )


def _same_crs(a: CRS, b: CRS) -> bool:
    try:
        return a.equals(b, ignore_axis_order=True) or (a.to_epsg() is not None and a.to_epsg() == b.to_epsg())
    except Exception:
        return False


def crs_units(crs: CRS) -> Units:
    """Horizontal and vertical units of a projected grid CRS (vertical = horizontal for 2-D)."""
    axes = crs.axis_info
    h = axes[0]
    v = next((a for a in axes if a.direction in ("up", "down")), None)
    if v is None:
        v = h
    return Units(h.unit_name, float(h.unit_conversion_factor), v.unit_name, float(v.unit_conversion_factor))


def _horizontal(crs: CRS) -> CRS:
    """The horizontal part of a compound CRS (what the GeoTIFF georeferencing carries)."""
    if crs.is_compound:
        return crs.sub_crs_list[0]
    return crs


def choose_grid_crs(source: CloudSource, requested: str | None) -> tuple[CRS, CRS, str]:
    """(source CRS, grid CRS, reason). ``requested`` is ``--crs`` (EPSG code or WKT) or None."""
    from sitemap.georef import utm_crs_for

    req = parse_user_crs(requested) if requested else None
    src = source.crs
    if src is None:
        if req is None:
            raise SitemapError("has no CRS record (neither WKT nor GeoTIFF VLR); set crs to say what the coordinates are", source.path, param="crs")
        src = req
        source.crs_record = "none (taken from --crs)"
    if req is not None:
        grid, reason = req, "--crs"
    elif src.is_projected or (src.is_compound and _horizontal(src).is_projected):
        grid, reason = src, "the cloud's own projected CRS"
    elif src.is_geocentric or src.is_geographic:
        lon, lat = _centroid_lonlat(source, src)
        grid, reason = utm_crs_for(lat, lon), "UTM zone of the cloud's centroid"
    else:
        raise SitemapError(f"CRS '{src.name}' is neither projected, geographic nor geocentric; set crs", source.path, param="crs")
    if not (grid.is_projected or (grid.is_compound and _horizontal(grid).is_projected)):
        raise SitemapError(f"crs: the grid CRS must be projected (got '{grid.name}')", param="crs")
    return src, grid, reason


def _centroid_lonlat(source: CloudSource, src: CRS) -> tuple[float, float]:
    centre = (source.mins + source.maxs) / 2.0
    t = Transformer.from_crs(src, CRS.from_epsg(4979) if src.is_geocentric else src.geodetic_crs, always_xy=True)
    lon, lat, *_ = t.transform(*centre[: 3 if src.is_geocentric else 2])
    if not (np.isfinite(lon) and np.isfinite(lat)):
        raise SitemapError("header bounds do not transform to a latitude/longitude; is the CRS right?", source.path)
    return float(lon), float(lat)


APPROX_CUBE_M = 16.0  # lattice of the approximate transform (a power of two: exact cube offsets)


class Reprojector:
    """Source CRS -> grid CRS for N points, heights in the grid's vertical unit.

    One pyproj Transformer per thread (they are not thread-safe). 3-D transforms for
    geocentric/geographic sources (z becomes ellipsoidal height); for a projected
    source z keeps its datum and is only rescaled between units. ``tolerance_m`` > 0:
    :meth:`in_place` on geocentric input uses the checked approximation of
    :mod:`sitemap.raster.approx` (the call form stays exact).
    """

    def __init__(self, src: CRS, grid: CRS, tolerance_m: float = 0.0) -> None:
        self.src, self.grid = src, grid
        self.identity = src == grid
        self.three_d = src.is_geocentric or (src.is_geographic and len(src.axis_info) == 3)
        self.dst = grid.to_3d() if self.three_d and not grid.is_compound and len(grid.axis_info) == 2 else grid
        if self.three_d:
            self.z_scale = 1.0
        else:
            src_v = 1.0 if src.is_geographic else crs_units(src).vertical_m
            self.z_scale = src_v / crs_units(grid).vertical_m
        self._local = threading.local()
        # GDAL-style approximation (sitemap.raster.approx) for geocentric input, the
        # stage's own map.laz: 16 m cubes in ECEF metres, checked to the tolerance.
        self.tolerance = tolerance_m / crs_units(grid).vertical_m if tolerance_m > 0 and src.is_geocentric and not self.identity else 0.0

    @property
    def approximate(self) -> bool:
        return self.tolerance > 0

    @property
    def description(self) -> str:
        if self.identity:
            return "none (points already in the grid CRS)"
        text = self._transformer().description
        if self.approximate:
            text += f"; interpolated linearly (an affine map per {APPROX_CUBE_M:g} m cube of control points), checked against it at each cube's corners and centre to {self.tolerance:g} {crs_units(self.grid).vertical_name} per cube (exact where exceeded)"
        return text

    def _approx(self):
        a = getattr(self._local, "approx", None)
        if a is None:
            from sitemap.raster.approx import ApproxTransform

            a = self._local.approx = ApproxTransform(self._exact, (APPROX_CUBE_M,) * 3, self.tolerance)
        return a

    def _exact(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        gx, gy, gz = self._transformer().transform(x, y, z)
        return np.asarray(gx, np.float64), np.asarray(gy, np.float64), np.asarray(gz, np.float64)

    def approx_stats(self):
        """The approximation's counters of this thread (None on the exact path)."""
        return getattr(self._local, "approx", None).stats if self.approximate and getattr(self._local, "approx", None) is not None else None

    def _transformer(self) -> Transformer:
        t = getattr(self._local, "t", None)
        if t is None:
            t = self._local.t = Transformer.from_crs(self.src, self.dst, always_xy=True)
        return t

    def __call__(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.identity:
            return x, y, z
        if self.three_d:
            gx, gy, gz = self._transformer().transform(x, y, z)
        else:
            gx, gy = self._transformer().transform(x, y)
            gz = z * self.z_scale if self.z_scale != 1.0 else z
        return np.asarray(gx, np.float64), np.asarray(gy, np.float64), np.asarray(gz, np.float64)

    def in_place(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like calling it, but overwrites the (float64, contiguous) inputs instead of allocating."""
        if self.identity:
            return x, y, z
        if self.approximate:
            return self._approx()(x, y, z)
        if self.three_d:
            self._transformer().transform(x, y, z, inplace=True)
        else:
            self._transformer().transform(x, y, inplace=True)
            if self.z_scale != 1.0:
                z *= self.z_scale
        return x, y, z


def xyz_reader(path: str | Path, parallel: bool = True):
    """A laspy reader that decodes only what gridding needs (x, y, z); LAZ with lazrs,
    decompressing in its own threads if ``parallel`` (a single reader), in this thread
    if not (one of several parallel readers: no oversubscription)."""
    import laspy

    sel = laspy.DecompressionSelection.XY_RETURNS_CHANNEL | laspy.DecompressionSelection.Z
    backend = laspy.LazBackend.LazrsParallel if parallel else laspy.LazBackend.Lazrs
    return laspy.open(path, laz_backend=backend if backend.is_available() else None, decompression_selection=sel)
