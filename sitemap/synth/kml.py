"""The sample design (``design.kml``) written exactly as Google Earth Pro saves a file.

Google Earth Pro's files have a recognisable shape the layers stage must read:
StyleMap/Style pairs, tab indentation, folders whose names carry the role,
``tessellate`` polygons clamped to the ground (altitude 0), coordinates as
``lon,lat,alt`` tuples on their own line with a trailing space. simplekml cannot
produce that layout (it writes ids like ``feat_1``, no StyleMaps, other
whitespace), so this is plain templated text, XML-escaped with the standard library.

Altitudes in KML are above mean sea level (EGM96); with clampToGround they are 0.
"""

from __future__ import annotations

from xml.sax.saxutils import escape

import numpy as np
from shapely.geometry import LineString, Polygon
from shapely.geometry.polygon import orient

from sitemap.synth.world import SiteWorld

# Role -> (style id, line colour, fill colour) in KML's aabbggrr.
_STYLES: dict[str, tuple[str, str, str]] = {
    "dig": ("dig", "ff0000ff", "660000ff"),
    "dump": ("dump", "ff00aaff", "6600aaff"),
    "neutral": ("neutral", "ffff5500", "66ff5500"),
    "nogo": ("nogo", "ff000000", "88000000"),
    "obstacle": ("obstacle", "ff00ffff", "6600ffff"),
    "mark": ("ylw-pushpin", "ff7f00aa", "667f00aa"),
}


def _style(sid: str, line: str, fill: str, hl: bool) -> str:
    suffix = "_hl" if hl else ""
    return (
        f'\t<Style id="s_{sid}{suffix}">\n'
        "\t\t<IconStyle>\n"
        f"\t\t\t<scale>{'1.3' if hl else '1.1'}</scale>\n"
        "\t\t\t<Icon>\n"
        "\t\t\t\t<href>http://maps.google.com/mapfiles/kml/pushpin/ylw-pushpin.png</href>\n"
        "\t\t\t</Icon>\n"
        '\t\t\t<hotSpot x="20" y="2" xunits="pixels" yunits="pixels"/>\n'
        "\t\t</IconStyle>\n"
        "\t\t<LineStyle>\n"
        f"\t\t\t<color>{line}</color>\n"
        "\t\t\t<width>2</width>\n"
        "\t\t</LineStyle>\n"
        "\t\t<PolyStyle>\n"
        f"\t\t\t<color>{fill}</color>\n"
        "\t\t</PolyStyle>\n"
        "\t</Style>\n"
    )


def _style_map(sid: str) -> str:
    return (
        f'\t<StyleMap id="m_{sid}">\n'
        "\t\t<Pair>\n\t\t\t<key>normal</key>\n"
        f"\t\t\t<styleUrl>#s_{sid}</styleUrl>\n"
        "\t\t</Pair>\n"
        "\t\t<Pair>\n\t\t\t<key>highlight</key>\n"
        f"\t\t\t<styleUrl>#s_{sid}_hl</styleUrl>\n"
        "\t\t</Pair>\n"
        "\t</StyleMap>\n"
    )


def _lonlat(world: SiteWorld, xy: np.ndarray) -> list[tuple[float, float]]:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    z = world.ground_height(xy[:, 0], xy[:, 1])
    z = np.where(np.isfinite(z), z, 0.0)
    lat, lon, _ = world.frame.enu_to_lla(np.column_stack([xy, z]))
    # Google Earth writes full double precision; 1e-10 deg is about 0.01 mm.
    return [(round(float(a), 10), round(float(b), 10)) for a, b in zip(lon, lat)]


def _coords(ll: list[tuple[float, float]]) -> str:
    return " ".join(f"{lon!r},{lat!r},0" for lon, lat in ll) + " "


def _polygon_pm(world: SiteWorld, name: str, role: str, poly: Polygon, indent: int, description: str = "") -> str:
    t = "\t" * indent
    ring = np.asarray(orient(poly, sign=1.0).exterior.coords)  # counter-clockwise, closed
    desc = f"{t}\t<description>{escape(description)}</description>\n" if description else ""
    return (
        f"{t}<Placemark>\n"
        f"{t}\t<name>{escape(name)}</name>\n"
        f"{desc}"
        f"{t}\t<styleUrl>#m_{_STYLES[role][0]}</styleUrl>\n"
        f"{t}\t<Polygon>\n"
        f"{t}\t\t<tessellate>1</tessellate>\n"
        f"{t}\t\t<outerBoundaryIs>\n"
        f"{t}\t\t\t<LinearRing>\n"
        f"{t}\t\t\t\t<coordinates>\n"
        f"{t}\t\t\t\t\t{_coords(_lonlat(world, ring))}\n"
        f"{t}\t\t\t\t</coordinates>\n"
        f"{t}\t\t\t</LinearRing>\n"
        f"{t}\t\t</outerBoundaryIs>\n"
        f"{t}\t</Polygon>\n"
        f"{t}</Placemark>\n"
    )


def _line_pm(world: SiteWorld, name: str, role: str, line: LineString, indent: int, description: str = "") -> str:
    t = "\t" * indent
    desc = f"{t}\t<description>{escape(description)}</description>\n" if description else ""
    return (
        f"{t}<Placemark>\n"
        f"{t}\t<name>{escape(name)}</name>\n"
        f"{desc}"
        f"{t}\t<styleUrl>#m_{_STYLES[role][0]}</styleUrl>\n"
        f"{t}\t<LineString>\n"
        f"{t}\t\t<tessellate>1</tessellate>\n"
        f"{t}\t\t<coordinates>\n"
        f"{t}\t\t\t{_coords(_lonlat(world, np.asarray(line.coords)))}\n"
        f"{t}\t\t</coordinates>\n"
        f"{t}\t</LineString>\n"
        f"{t}</Placemark>\n"
    )


def _point_pm(world: SiteWorld, name: str, xy: tuple[float, float], indent: int) -> str:
    t = "\t" * indent
    ((lon, lat),) = _lonlat(world, np.array([xy]))
    return (
        f"{t}<Placemark>\n"
        f"{t}\t<name>{escape(name)}</name>\n"
        f"{t}\t<styleUrl>#m_{_STYLES['mark'][0]}</styleUrl>\n"
        f"{t}\t<Point>\n"
        f"{t}\t\t<gx:drawOrder>1</gx:drawOrder>\n"
        f"{t}\t\t<coordinates>{lon!r},{lat!r},0</coordinates>\n"
        f"{t}\t</Point>\n"
        f"{t}</Placemark>\n"
    )


def design_kml(world: SiteWorld, name: str = "design.kml") -> str:
    """The sample site's design as Google Earth Pro KML text.

    Roles are carried both ways Google Earth users do it: by a placemark's own name
    (``dig depth=1.0``, ``neutral ...``) and by an enclosing folder's name
    (``dump``, ``nogo``, ``obstacle``).
    """
    d = world.features["design"]
    depth = float(d["dig_depth"])
    styles = "".join(_style_map(s) + _style(s, ln, fl, False) + _style(s, ln, fl, True) for s, ln, fl in _STYLES.values())
    body = (
        "\t<Folder>\n\t\t<name>Aushub</name>\n\t\t<open>1</open>\n"
        + _polygon_pm(world, f"dig depth={depth:.1f}", "dig", d["dig"], 2, f"Etappe 1, Sohle {depth:.1f} m unter Terrain")
        + "\t</Folder>\n"
        "\t<Folder>\n\t\t<name>dump</name>\n"
        + _polygon_pm(world, "Deponie Ost", "dump", d["dump"], 2)
        + "\t</Folder>\n"
        + _polygon_pm(world, "neutral Zwischenlager", "neutral", d["neutral"], 1, "temporary dump")
        + "\t<Folder>\n\t\t<name>nogo</name>\n"
        + _polygon_pm(world, "Baugrube alt", "nogo", d["nogo"], 2, "existing pit: no dig, no dump, no drive")
        + "\t</Folder>\n"
        "\t<Folder>\n\t\t<name>obstacle</name>\n"
        + _line_pm(world, "Bauzaun", "obstacle", d["obstacle"], 2, "site fence")
        + "\t</Folder>\n"
        + _point_pm(world, "Vermessungspunkt 1", d["survey_mark"], 1)
    )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2" '
        'xmlns:kml="http://www.opengis.net/kml/2.2" xmlns:atom="http://www.w3.org/2005/Atom">\n'
        "<Document>\n"
        f"\t<name>{escape(name)}</name>\n" + styles + body + "</Document>\n</kml>\n"
    )
