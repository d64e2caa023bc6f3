"""Point-cloud input: open a LAS/LAZ, read its header and CRS records, and the reader
that decodes only x, y, z.

CRS records: LAS 1.4 files flag in the header (global encoding bit 4) that the WKT
record is authoritative; older files carry GeoTIFF keys. When a file has both and
they disagree, the authoritative one wins (WKT if the bit is set, else GeoTIFF) and
the disagreement is reported. Coordinates are read as the header's scaled float64.
GeoTIFF VerticalCSTypeGeoKey / VerticalUnitsGeoKey (which laspy does not read) make
the CRS compound and give the z unit; what the heights become is
:mod:`sitemap.raster.gridcrs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pyproj import CRS
from pyproj.exceptions import CRSError

from sitemap.errors import SitemapError
from sitemap.raster.crs import compound, crs_units, same_crs, vertical_in_unit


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
        if same_crs(crs, other):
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


def xyz_reader(path: str | Path, parallel: bool = True):
    """A laspy reader that decodes only what gridding needs (x, y, z); LAZ with lazrs,
    decompressing in its own threads if ``parallel`` (a single reader), in this thread
    if not (one of several parallel readers: no oversubscription)."""
    import laspy

    sel = laspy.DecompressionSelection.XY_RETURNS_CHANNEL | laspy.DecompressionSelection.Z
    backend = laspy.LazBackend.LazrsParallel if parallel else laspy.LazBackend.Lazrs
    return laspy.open(path, laz_backend=backend if backend.is_available() else None, decompression_selection=sel)
