"""KML 2.2 / KMZ as Google Earth Pro writes them -> :class:`Design`.

Parsed with defusedxml (expat with entity expansion, external references and DTDs
refused), so an XXE or billion-laughs file is rejected before anything is expanded
or fetched. Only the parts of KML that carry a design are read: Document/Folder
nesting (folder names give roles), Placemark name/description/ExtendedData, and
Polygon (outer + inner boundaries), LineString, LinearRing, Point and MultiGeometry
with their altitudeMode (or gx:altitudeMode). Styles, ``gx:`` extensions, overlays
and network links are skipped (network links are never fetched).
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element

import numpy as np

from sitemap.errors import SitemapError
from sitemap.layers.design import AltitudeMode, Design, Drawn, DrawnLine, DrawnPolygon

MAX_KML_BYTES = 64 * 1024 * 1024  # a hand-drawn design is kilobytes; refuse absurd files early

GX_NS = "http://www.google.com/kml/ext/2.2"
_KML_NS = re.compile(r"^(|http://www\.opengis\.net/kml/2\.\d|http://earth\.google\.com/kml/2\.\d)$")
_ALTITUDE_MODES: dict[str, AltitudeMode] = {
    "clamptoground": "clampToGround",
    "clamptoseafloor": "clampToGround",  # gx: same meaning on land
    "relativetoground": "relativeToGround",
    "relativetoseafloor": "relativeToGround",
    "absolute": "absolute",
}


def read_kml(path: str | Path) -> Design:
    path = Path(path)
    return parse_kml(_read_limited(path), path, "kml")


def read_kmz(path: str | Path) -> Design:
    """A KMZ is a zip: its ``doc.kml`` (Google Earth's name) or else the first ``.kml`` entry."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = [i for i in zf.infolist() if i.filename.lower().endswith(".kml") and not i.is_dir()]
            if not infos:
                raise SitemapError("KMZ holds no .kml file", path)
            info = next((i for i in infos if i.filename.lower() == "doc.kml"), infos[0])
            if info.file_size > MAX_KML_BYTES:
                raise SitemapError(
                    f"{info.filename} in the KMZ is {info.file_size / 1e6:.0f} MB uncompressed; refusing more than {MAX_KML_BYTES / 1e6:.0f} MB", path
                )
            with zf.open(info) as fh:
                data = fh.read(MAX_KML_BYTES + 1)
    except zipfile.BadZipFile as exc:
        raise SitemapError(f"not a KMZ (zip) file ({exc})", path) from exc
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror or exc})", path) from exc
    if len(data) > MAX_KML_BYTES:
        raise SitemapError("KML inside the KMZ is larger than declared", path)
    design = parse_kml(data, path, "kmz")
    design.notes.insert(0, f"read {info.filename} from the KMZ")
    return design


def parse_kml(data: bytes, path: Path, fmt: str = "kml") -> Design:
    root = _parse_xml(data, path)
    ns, local = _split(root.tag)
    if not _KML_NS.match(ns) or local not in ("kml", "Document", "Folder"):
        raise SitemapError(f"not a KML file (root element <{local}>)", path)
    reader = _Reader(path)
    if local == "Folder":
        reader.walk(root, (_text(root, "name"),))
    else:
        reader.walk(root, ())
    return Design(path=path, format=fmt, items=reader.items, notes=reader.notes)  # type: ignore[arg-type]


# -- XML --------------------------------------------------------------------------
def _read_limited(path: Path) -> bytes:
    try:
        size = path.stat().st_size
        if size > MAX_KML_BYTES:
            raise SitemapError(f"file is {size / 1e6:.0f} MB; refusing a KML larger than {MAX_KML_BYTES / 1e6:.0f} MB", path)
        return path.read_bytes()
    except FileNotFoundError:
        raise SitemapError("file not found", path) from None
    except IsADirectoryError:
        raise SitemapError("is a directory, expected a KML file", path) from None
    except OSError as exc:
        raise SitemapError(f"cannot read ({exc.strerror or exc})", path) from exc


def _parse_xml(data: bytes, path: Path) -> Element:
    import defusedxml
    import defusedxml.ElementTree as DET

    try:
        # forbid_dtd: KML never needs a DTD, and refusing it stops XXE, billion-laughs
        # and external-DTD payloads at the first line, before any entity is declared.
        return DET.fromstring(data, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except defusedxml.DTDForbidden:
        raise SitemapError(
            "refused: the file has a <!DOCTYPE> declaration; DTDs and entities (XXE, billion laughs) are not allowed in KML, nothing was expanded",
            path,
        ) from None
    except defusedxml.EntitiesForbidden as exc:
        raise SitemapError(f"refused: the file declares XML entity '{exc.name}' (XXE / entity expansion); nothing was expanded", path) from None
    except defusedxml.ExternalReferenceForbidden:
        raise SitemapError("refused: the file references an external resource (XXE); nothing was fetched", path) from None
    except DET.ParseError as exc:
        line, col = getattr(exc, "position", (0, 0))
        reason = str(exc).split(":")[0]
        raise SitemapError(f"malformed XML at line {line}, column {col + 1}: {reason}", path) from None


def _split(tag: object) -> tuple[str, str]:
    if not isinstance(tag, str):  # comments, processing instructions
        return "#", ""
    if tag.startswith("{"):
        ns, local = tag[1:].split("}", 1)
        return ns, local
    return "", tag


def _is_kml(tag: object) -> bool:
    return bool(_KML_NS.match(_split(tag)[0]))


def _child(el: Element, local: str, gx: bool = False) -> Element | None:
    for c in el:
        ns, name = _split(c.tag)
        if name == local and (_KML_NS.match(ns) or (gx and ns == GX_NS)):
            return c
    return None


def _children(el: Element, local: str) -> list[Element]:
    return [c for c in el if _is_kml(c.tag) and _split(c.tag)[1] == local]


def _text(el: Element, local: str) -> str:
    c = _child(el, local)
    return " ".join((c.text or "").split()) if c is not None else ""  # CDATA arrives as text


# -- KML structure ------------------------------------------------------------------
class _Reader:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.items: list[Drawn] = []
        self.notes: list[str] = []

    def walk(self, el: Element, folders: tuple[str, ...]) -> None:
        for c in el:
            ns, local = _split(c.tag)
            if not _KML_NS.match(ns):
                continue  # gx:Tour, atom:author, comments ...
            if local == "Document":  # a document's name is a file title, not a role
                self.walk(c, folders)
            elif local == "Folder":
                self.walk(c, (_text(c, "name"), *folders))
            elif local == "Placemark":
                self.placemark(c, folders)
            elif local == "NetworkLink":
                self.notes.append(f"network link '{_text(c, 'name')}' ignored (never fetched)")
            elif local.endswith("Overlay"):
                self.notes.append(f"{local} '{_text(c, 'name')}' ignored")

    def placemark(self, el: Element, folders: tuple[str, ...]) -> None:
        item = Drawn(
            name=_text(el, "name"),
            description=_text(el, "description"),
            folders=folders,
            properties=_extended_data(el),
            index=len(self.items) + 1,
        )
        for c in el:
            ns, local = _split(c.tag)
            if _KML_NS.match(ns) and local in ("Polygon", "LineString", "LinearRing", "Point", "MultiGeometry", "Model"):
                self.geometry(c, item)
            elif ns == GX_NS and local in ("Track", "MultiTrack"):
                self.notes.append(f"{item.label}: gx:{local} ignored")
        self.items.append(item)

    def geometry(self, el: Element, item: Drawn) -> None:
        local = _split(el.tag)[1]
        if local == "MultiGeometry":
            for c in el:
                if _is_kml(c.tag) and _split(c.tag)[1] in ("Polygon", "LineString", "LinearRing", "Point", "MultiGeometry", "Model"):
                    self.geometry(c, item)
            return
        if local == "Model":
            self.notes.append(f"{item.label}: 3-D model ignored")
            return
        mode = self.altitude_mode(el, item)
        if local == "Polygon":
            outer = _child(el, "outerBoundaryIs")
            ring = _child(outer, "LinearRing") if outer is not None else None
            if ring is None:
                raise SitemapError(f"{item.label}: polygon without outerBoundaryIs/LinearRing", self.path)
            inners = [r for ib in _children(el, "innerBoundaryIs") for r in _children(ib, "LinearRing")]
            item.polygons.append(DrawnPolygon(self.coords(ring, item), [self.coords(r, item) for r in inners], mode))
        elif local == "LinearRing":  # a bare ring in a placemark: an area without holes
            item.polygons.append(DrawnPolygon(self.coords(el, item), [], mode))
        elif local == "LineString":
            item.lines.append(DrawnLine(self.coords(el, item), mode))
        elif local == "Point":
            item.points.append(self.coords(el, item))

    def altitude_mode(self, el: Element, item: Drawn) -> AltitudeMode:
        c = _child(el, "altitudeMode", gx=True)
        if c is None:
            return "clampToGround"  # KML's default
        mode = _ALTITUDE_MODES.get((c.text or "").strip().lower())
        if mode is None:
            self.notes.append(f"{item.label}: unknown altitudeMode '{(c.text or '').strip()}', read as clampToGround")
            return "clampToGround"
        return mode

    def coords(self, el: Element, item: Drawn) -> np.ndarray:
        c = _child(el, "coordinates")
        try:
            return parse_coordinates(c.text if c is not None else "")
        except ValueError as exc:
            raise SitemapError(f"{item.label}: {exc}", self.path) from None


def parse_coordinates(text: str | None) -> np.ndarray:
    """KML ``lon,lat[,alt]`` tuples separated by any whitespace -> (N, 3), alt NaN when absent."""
    # Some writers put spaces after the commas; glue tuples back before splitting.
    tuples = re.sub(r"\s*,\s*", ",", (text or "").strip()).split()
    if not tuples:
        raise ValueError("no coordinates")
    out = np.full((len(tuples), 3), np.nan)
    for i, tup in enumerate(tuples):
        parts = tup.strip(",").split(",")
        if len(parts) not in (2, 3):
            raise ValueError(f"coordinate '{tup}' must be lon,lat or lon,lat,alt")
        try:
            out[i, : len(parts)] = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"coordinate '{tup}' is not numeric") from None
    if not np.isfinite(out[:, :2]).all():
        raise ValueError("non-finite coordinate")
    if (np.abs(out[:, 0]) > 180).any() or (np.abs(out[:, 1]) > 90).any():
        bad = out[(np.abs(out[:, 0]) > 180) | (np.abs(out[:, 1]) > 90)][0]
        raise ValueError(f"coordinate {bad[0]:g},{bad[1]:g} is not lon,lat in degrees")
    return out


def _extended_data(el: Element) -> dict[str, str]:
    """<ExtendedData><Data name=..><value>, and <SchemaData><SimpleData name=..> (QGIS) -> lower-case keys."""
    ext = _child(el, "ExtendedData")
    props: dict[str, str] = {}
    if ext is None:
        return props
    for data in _children(ext, "Data"):
        if data.get("name"):
            props[data.get("name", "").strip().lower()] = _text(data, "value")
    for sd in _children(ext, "SchemaData"):
        for simple in _children(sd, "SimpleData"):
            if simple.get("name"):
                props[simple.get("name", "").strip().lower()] = " ".join((simple.text or "").split())
    return props
