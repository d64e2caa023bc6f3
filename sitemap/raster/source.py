"""Point-cloud input: open a LAS/LAZ, find its CRS and units, choose the grid CRS,
and stream the points in chunks reprojected to it.

CRS records: LAS 1.4 files flag in the header (global encoding bit 4) that the WKT
record is authoritative; older files carry GeoTIFF keys. When a file has both and
they disagree, the authoritative one wins (WKT if the bit is set, else GeoTIFF) and
the disagreement is reported. Coordinates are read as the header's scaled float64.

Heights: the grid is always in metres, heights WGS84 ellipsoidal metres where the
file says what its heights are. Geocentric and geographic-3D input is ellipsoidal
already. A vertical CRS (a compound CRS in the WKT, GeoTIFF VerticalCSTypeGeoKey /
VerticalUnitsGeoKey, or ``vertical_crs``) is converted by PROJ with the geoid grid
proj-data ships (EGM96: ``egm96_15.gtx``); a datum whose grid is missing is refused
rather than passed through PROJ's "ballpark" (heights unchanged). A file with no
vertical information keeps its heights' datum (reported as unknown), with z taken
in the GeoTIFF vertical unit if given, else in the horizontal unit (LAS practice),
converted to metres.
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
    z_unit: tuple[str, float] | None = None  # GeoTIFF VerticalUnitsGeoKey: (name, metres per unit)


def parse_user_crs(text: str, param: str = "crs") -> CRS:
    try:
        return CRS.from_user_input(text.strip())
    except (CRSError, TypeError, ValueError) as exc:
        raise SitemapError(f"{param}: not a CRS that PROJ knows ({str(exc).splitlines()[0]})", param=param) from None


def open_cloud(path: str | Path) -> CloudSource:
    """Read the header and CRS records of a LAS/LAZ file (no points yet); SitemapError for a
    file laspy cannot read or a header that contradicts itself or the file's size."""
    import laspy
    from laspy.vlrs.known import GeoKeyDirectoryVlr, WktCoordinateSystemVlr

    path = Path(path)
    if not path.exists():
        raise SitemapError("file not found", path)
    try:
        with laspy.open(path) as reader:
            header = reader.header
            records = list(header.vlrs) + list(header.evlrs or [])
    except Exception as exc:  # laspy raises many types (and struct/IndexError) on a garbage header
        raise SitemapError(f"not a readable LAS/LAZ file ({_first_line(exc)})", path) from None
    check_header(header, path)
    parsed: dict[str, CRS] = {}
    notes: list[str] = []
    z_unit = None
    for rec in records:
        kind = "wkt" if isinstance(rec, WktCoordinateSystemVlr) else "geotiff" if isinstance(rec, GeoKeyDirectoryVlr) else None
        if kind is None or kind in parsed:
            continue
        try:
            crs = rec.parse_crs()
            if kind == "geotiff" and crs is not None:
                crs, z_unit = _geotiff_vertical(rec, crs)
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
        z_unit=z_unit if record.startswith("geotiff") else None,
    )


def _first_line(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__


def check_header(header, path: Path) -> None:  # noqa: ANN001 - laspy.LasHeader
    """SitemapError unless the header's bounds, scales and point count are plausible: a
    garbage or truncated header must not turn into a huge grid or a read past the end."""
    mins, maxs = np.asarray(header.mins, np.float64), np.asarray(header.maxs, np.float64)
    scales = np.asarray(header.scales, np.float64)
    if not (np.all(np.isfinite(scales)) and np.all(scales > 0)):
        raise SitemapError(f"header scale factors {scales.tolist()} are not positive numbers (garbage header?)", path)
    if int(header.point_count) > 0 and not (np.all(np.isfinite(mins)) and np.all(np.isfinite(maxs)) and np.all(mins <= maxs)):
        raise SitemapError(f"header bounds min {mins.tolist()} max {maxs.tolist()} are not a box (garbage header?)", path)
    size = path.stat().st_size
    offset = int(header.offset_to_point_data)
    if offset > size:
        raise SitemapError(f"header puts the points at byte {offset} but the file has {size} bytes (truncated?)", path)
    if not getattr(header, "are_points_compressed", path.suffix.lower() == ".laz"):  # LAS: the size is known
        need = offset + int(header.point_count) * int(header.point_format.size)
        if need > size:
            have = max(0, size - offset) // max(1, int(header.point_format.size))
            raise SitemapError(f"header says {int(header.point_count)} points but the file holds at most {have} (truncated?)", path)


# GeoTIFF keys laspy does not read: VerticalCSTypeGeoKey and VerticalUnitsGeoKey.
_VERTICAL_CS_KEY, _VERTICAL_UNITS_KEY = 4096, 4099
_GEOTIFF_UNITS = {9001: ("metre", 1.0), 9002: ("foot", 0.3048), 9003: ("US survey foot", 1200.0 / 3937.0)}


def _geotiff_vertical(rec, crs: CRS) -> tuple[CRS, tuple[str, float] | None]:  # noqa: ANN001 - GeoKeyDirectoryVlr
    """The GeoTIFF CRS with its vertical CRS (a compound CRS) if the keys give one, and the z unit."""
    vcs, unit = None, None
    for key in rec.geo_keys:
        if key.id == _VERTICAL_CS_KEY and 1024 <= key.value_offset <= 32766:
            try:
                vcs = CRS.from_epsg(key.value_offset)
            except CRSError:
                vcs = None
        elif key.id == _VERTICAL_UNITS_KEY and key.value_offset in _GEOTIFF_UNITS:
            unit = _GEOTIFF_UNITS[key.value_offset]
    if vcs is None or not vcs.is_vertical:
        return crs, unit
    if unit is not None and abs(crs_units(vcs).vertical_m - unit[1]) > 1e-12:
        vcs = vertical_in_unit(vcs, *unit)
    return compound(crs, vcs), unit


def vertical_in_unit(vcs: CRS, name: str, metres: float) -> CRS:
    """The vertical CRS ``vcs`` with heights in another length unit (same datum)."""
    d = vcs.to_json_dict()
    d.pop("id", None)
    d["name"] = f"{vcs.name} ({name})"
    for axis in d["coordinate_system"]["axis"]:
        axis["unit"] = {"type": "LinearUnit", "name": name, "conversion_factor": metres}
    return CRS.from_json_dict(d)


def compound(horizontal: CRS, vertical: CRS) -> CRS:
    from pyproj.crs import CompoundCRS

    return CRS(CompoundCRS(f"{horizontal.name} + {vertical.name}", [horizontal, vertical]).to_json())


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


@dataclass(frozen=True)
class Heights:
    """What the file's z is and how it becomes the grid's height (always metres)."""

    datum: str  # of the grid's heights: ELLIPSOIDAL or "unknown"
    source: str  # what the file's z is, e.g. "EGM96 height (US survey foot)", "ellipsoidal (geocentric)"
    record: str  # where that came from: the CRS record, GeoTIFF keys, vertical_crs, or "none"
    z_to_m: float = 1.0  # metres per file z unit where z is only rescaled (no vertical transformation)

    @property
    def ellipsoidal(self) -> bool:
        return self.datum == ELLIPSOIDAL


ELLIPSOIDAL = "WGS84 ellipsoidal"


def is_metric_projected(crs: CRS) -> bool:
    crs = _horizontal(crs)
    return crs.is_projected and all(abs(a.unit_conversion_factor - 1.0) < 1e-12 for a in crs.axis_info[:2])


def choose_grid_crs(source: CloudSource, requested: str | None, vertical: str | None = None) -> tuple[CRS, CRS, str, Heights]:
    """(source CRS, grid CRS, reason, heights). ``requested`` is the ``crs`` parameter: None or
    ``auto`` (the cloud's own CRS if projected in metres, else the UTM zone of its centroid),
    ``utm``, or an EPSG code / WKT; for a file without a CRS record it is the file's CRS and the
    grid follows the default rule. ``vertical`` (``vertical_crs``): the heights' CRS, or
    ``ellipsoidal``. The source CRS returned is the one points are transformed from: 3-D
    (compound, geocentric or geographic 3-D) when the heights are converted by PROJ."""
    from sitemap.georef import utm_crs_for

    key = (requested or "auto").strip().lower()
    req = parse_user_crs(requested) if key not in ("auto", "utm") else None  # type: ignore[arg-type]
    src = source.crs
    if src is None:
        if req is None:
            raise SitemapError("has no CRS record (neither WKT nor GeoTIFF VLR); set crs to say what the coordinates are", source.path, param="crs")
        src, req = req, None
        source.crs_record = "none (taken from the crs parameter)"
    h = _horizontal(src)
    if not (h.is_projected or h.is_geographic or h.is_geocentric):
        raise SitemapError(f"CRS '{src.name}' is neither projected, geographic nor geocentric; set crs", source.path, param="crs")
    if req is not None:
        grid, reason = _horizontal(req), "the crs parameter"
        if not is_metric_projected(grid):
            unit = grid.axis_info[0].unit_name if grid.axis_info else "?"
            raise SitemapError(f"crs: the grid CRS must be projected in metres (got '{grid.name}' in {unit}); heights and cells are metres", param="crs")
    elif key == "auto" and is_metric_projected(src):
        grid, reason = h if len(h.axis_info) == 2 else _to_2d(h), "the cloud's own projected CRS"
    else:
        lon, lat = _centroid_lonlat(source, src)
        why = "crs=utm" if key == "utm" else ("the cloud's CRS is not in metres" if h.is_projected else "the cloud's CRS is not projected")
        try:
            grid = utm_crs_for(lat, lon)
        except ValueError:
            raise SitemapError(
                f"the cloud's centre (lon {lon:.4f}, lat {lat:.4f}) has no UTM zone; is its CRS right? else set crs", source.path, param="crs"
            ) from None
        reason = f"UTM zone of the cloud's centroid ({why})"
    src3d, heights = source_heights(source, src, vertical)
    return src3d, grid, reason, heights


def _to_2d(crs: CRS) -> CRS:
    return crs.to_2d() if hasattr(crs, "to_2d") else crs


def source_heights(source: CloudSource, src: CRS, vertical: str | None) -> tuple[CRS, Heights]:
    """The CRS points are transformed from and what their heights are (see :class:`Heights`)."""
    horizontal = _horizontal(src)
    three_d = src.is_geocentric or (not src.is_compound and len(src.axis_info) == 3)
    z_unit = source.z_unit or (horizontal.axis_info[0].unit_name, float(horizontal.axis_info[0].unit_conversion_factor))
    if horizontal.is_geographic and source.z_unit is None:
        z_unit = ("metre", 1.0)  # degrees say nothing about z; LAS practice for lon/lat files is metres
    if vertical is not None and vertical.strip():
        if three_d:
            raise SitemapError(
                f"vertical_crs: the file's CRS '{src.name}' is 3-D (its heights are ellipsoidal already); leave vertical_crs unset",
                source.path,
                param="vertical_crs",
            )
        if vertical.strip().lower() == "ellipsoidal":
            return horizontal, Heights(ELLIPSOIDAL, f"ellipsoidal ({z_unit[0]})", "vertical_crs", z_unit[1])
        vcs = parse_user_crs(vertical, "vertical_crs")
        if vcs.is_compound:
            vcs = vcs.sub_crs_list[1]
        if not vcs.is_vertical:
            raise SitemapError(
                f"vertical_crs: '{vcs.name}' is not a vertical CRS (give e.g. EPSG:5773 for EGM96 heights, or 'ellipsoidal')", param="vertical_crs"
            )
        return compound(horizontal, vcs), Heights(ELLIPSOIDAL, vcs.name, "vertical_crs")
    if src.is_geocentric:
        return src, Heights(ELLIPSOIDAL, "ellipsoidal (geocentric)", source.crs_record)
    if three_d:
        return src, Heights(ELLIPSOIDAL, "ellipsoidal (3-D CRS)", source.crs_record)
    if src.is_compound:
        return src, Heights(ELLIPSOIDAL, src.sub_crs_list[1].name, f"compound CRS ({source.crs_record})")
    return src, Heights("unknown", f"no vertical CRS; z in {z_unit[0]}", "none", z_unit[1])


def area_of_use_warnings(source: CloudSource, src: CRS, grid: CRS) -> list[str]:
    """A warning for each CRS whose area of use the cloud's centre lies far outside of."""
    try:
        lon, lat = _centroid_lonlat(source, src)
    except SitemapError:
        return []
    out = []
    for what, crs in (("the cloud's CRS", _horizontal(src)), ("the grid CRS", grid)):
        if what == "the grid CRS" and _same_crs(crs, _horizontal(src)):
            break
        aou = crs.area_of_use
        if aou is None or aou.west > aou.east:  # none given, or across the antimeridian
            continue
        mx, my = max(1.0, 0.25 * (aou.east - aou.west)), max(1.0, 0.25 * (aou.north - aou.south))
        if not (aou.west - mx <= lon <= aou.east + mx and aou.south - my <= lat <= aou.north + my):
            out.append(
                f"the cloud's centre (lon {lon:.4f}, lat {lat:.4f}) lies far outside the area of use of {what} '{crs.name}' "
                f"({aou.name}: lon {aou.west:g}..{aou.east:g}, lat {aou.south:g}..{aou.north:g}); is the CRS right?"
            )
    return out


def _centroid_lonlat(source: CloudSource, src: CRS) -> tuple[float, float]:
    centre = (source.mins + source.maxs) / 2.0
    h = _horizontal(src)
    t = Transformer.from_crs(h, CRS.from_epsg(4979) if h.is_geocentric else h.geodetic_crs, always_xy=True)
    lon, lat, *_ = t.transform(*centre[: 3 if h.is_geocentric else 2])
    if not (np.isfinite(lon) and np.isfinite(lat)):
        raise SitemapError("header bounds do not transform to a latitude/longitude; is the CRS right?", source.path, param="crs")
    return float(lon), float(lat)


APPROX_CUBE_M = 16.0  # lattice of the approximate transform (a power of two: exact cube offsets)


def use_system_proj_data() -> None:
    """Add the system PROJ data directory (Debian proj-data's geoid grids) to pyproj's search
    path: pyproj's wheel ships without the grids, and PROJ then silently falls back to a
    "ballpark" vertical transformation (heights unchanged)."""
    import os

    import pyproj

    from sitemap.layers.geoid import SYSTEM_PROJ_DIR

    if Path(SYSTEM_PROJ_DIR).is_dir() and SYSTEM_PROJ_DIR not in pyproj.datadir.get_data_dir().split(os.pathsep):
        pyproj.datadir.append_data_dir(SYSTEM_PROJ_DIR)


def _wgs84_like(crs: CRS) -> bool:
    """The CRS's ellipsoid is WGS 84 or GRS 1980 (0.1 mm apart in height)."""
    e = crs.ellipsoid
    return e is not None and abs(e.semi_major_metre - 6378137.0) < 1e-3 and abs(e.inverse_flattening - 298.2572) < 1e-3


def vertical_operation(src: CRS, dst: CRS, path: Path | str | None = None) -> tuple[int, Transformer]:
    """The first PROJ operation src -> dst that converts heights with grids at hand, as (its
    index in the TransformerGroup, the transformer); SitemapError naming the vertical datum
    and the missing grids when PROJ would only offer its ballpark (heights unchanged)."""
    import warnings

    from pyproj.transformer import TransformerGroup

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "best transformation is not available": decided below
        group = TransformerGroup(src, dst, always_xy=True)
    for i, t in enumerate(group.transformers):
        if "ballpark vertical" in t.description.lower():
            continue
        if all(g.available for op in t.operations for g in op.grids):
            return i, t
    vname = src.sub_crs_list[1].name if src.is_compound else src.name
    missing = sorted({g.short_name for op in group.unavailable_operations for g in op.grids if not g.available})
    need = f"needs grid {', '.join(missing[:3])}" if missing else "no transformation known to PROJ"
    raise SitemapError(
        f"heights are {vname}: PROJ cannot convert them to WGS84 ellipsoidal heights here ({need}; not in proj-data); "
        "set vertical_crs to a datum it can convert (EPSG:5773 EGM96 height) or to 'ellipsoidal'",
        path,
        param="vertical_crs",
    )


class Reprojector:
    """Source CRS -> grid CRS for N points, heights in metres.

    One pyproj Transformer per thread (they are not thread-safe). 3-D transforms for
    geocentric, geographic-3D and compound sources make z the WGS84 ellipsoidal height
    (a grid CRS on another ellipsoid goes through EPSG:4979 first); for a 2-D source z
    keeps its datum and is only rescaled by ``z_to_m`` (default: the source's unit per
    the grid's). ``tolerance_m`` > 0: :meth:`in_place` on geocentric input uses the
    checked approximation of :mod:`sitemap.raster.approx` (the call form stays exact).
    """

    def __init__(self, src: CRS, grid: CRS, tolerance_m: float = 0.0, z_to_m: float | None = None) -> None:
        use_system_proj_data()
        self.src, self.grid = src, grid
        self.three_d = src.is_geocentric or src.is_compound or (len(src.axis_info) == 3 and not grid.is_compound)
        self.two_step = self.three_d and not _wgs84_like(grid)
        self.dst = grid.to_3d() if self.three_d and not self.two_step and not grid.is_compound and len(grid.axis_info) == 2 else grid
        if self.three_d:
            self.z_scale = 1.0
        elif z_to_m is not None:
            self.z_scale = z_to_m / crs_units(grid).vertical_m
        else:
            src_v = 1.0 if src.is_geographic else crs_units(src).vertical_m
            self.z_scale = src_v / crs_units(grid).vertical_m
        self.identity = src == grid and self.z_scale == 1.0
        self._local = threading.local()
        # Operation index in PROJ's candidates for a compound source (checked once: the grids exist).
        self._op = vertical_operation(src, CRS.from_epsg(4979) if self.two_step else self.dst)[0] if src.is_compound else None
        # GDAL-style approximation (sitemap.raster.approx) for geocentric input, the
        # stage's own map.laz: 16 m cubes in ECEF metres, checked to the tolerance.
        self.tolerance = tolerance_m / crs_units(grid).vertical_m if tolerance_m > 0 and src.is_geocentric and not self.identity else 0.0

    @property
    def approximate(self) -> bool:
        return self.tolerance > 0

    @property
    def grids(self) -> list[str]:
        """The grid files the transformation uses (e.g. the geoid model)."""
        if self.identity:
            return []
        return sorted({g.full_name or g.short_name for op in self._transformer().operations for g in op.grids if g.available})

    @property
    def description(self) -> str:
        if self.identity:
            return "none (points already in the grid CRS)"
        text = self._transformer().description
        if self.two_step:
            text += f"; then {self._horizontal_step().description}"
        if self.approximate:
            text += (
                f"; interpolated linearly (an affine map per {APPROX_CUBE_M:g} m cube of control points), checked against it at each cube's "
                f"corners and centre to {self.tolerance:g} {crs_units(self.grid).vertical_name} per cube (exact where exceeded)"
            )
        return text

    def _approx(self):
        a = getattr(self._local, "approx", None)
        if a is None:
            from sitemap.raster.approx import ApproxTransform

            a = self._local.approx = ApproxTransform(self._exact, (APPROX_CUBE_M,) * 3, self.tolerance)
        return a

    def _exact(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        gx, gy, gz = self._transformer().transform(x, y, z)
        if self.two_step:
            gx, gy = self._horizontal_step().transform(gx, gy)
        return np.asarray(gx, np.float64), np.asarray(gy, np.float64), np.asarray(gz, np.float64)

    def approx_stats(self):
        """The approximation's counters of this thread (None on the exact path)."""
        return getattr(self._local, "approx", None).stats if self.approximate and getattr(self._local, "approx", None) is not None else None

    def _transformer(self) -> Transformer:
        t = getattr(self._local, "t", None)
        if t is None:
            dst = CRS.from_epsg(4979) if self.two_step else self.dst
            if self._op is not None:
                import warnings

                from pyproj.transformer import TransformerGroup

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    t = TransformerGroup(self.src, dst, always_xy=True).transformers[self._op]
            else:
                t = Transformer.from_crs(self.src, dst, always_xy=True)
            self._local.t = t
        return t

    def _horizontal_step(self) -> Transformer:
        t = getattr(self._local, "h", None)
        if t is None:
            t = self._local.h = Transformer.from_crs(CRS.from_epsg(4326), self.grid, always_xy=True)
        return t

    def __call__(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.identity:
            return x, y, z
        if self.three_d:
            return self._exact(np.asarray(x, np.float64), np.asarray(y, np.float64), np.asarray(z, np.float64))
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
            if self.two_step:
                self._horizontal_step().transform(x, y, inplace=True)
        else:
            if not (self.src == self.grid):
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
