"""Writes the generated KML fixtures of tests/test_layers*.py and their truth files.

Run once (``python tests/data/kml/make_fixtures.py``); the outputs are committed.
Geometry is designed in UTM 32N metres on the test grid (x 0..60 m, y 0..40 m from
E 466000, N 5251000) and written as WGS84 lon/lat with 8 decimals (~1 mm), the
way Google Earth Pro writes files (StyleMaps, tabs, coordinates on their own line
with a trailing space). Edges sit 2-3 cm off the cell-centre lines of the 0.1 m
test grid, so rounding never moves a cell across an edge. ``*.truth.json`` holds
each drawn item's role and lon/lat rings, for the tests' independent expected mask.
"""

from __future__ import annotations

import json
from pathlib import Path

from pyproj import Transformer

E0, N0 = 466000.0, 5251000.0
HERE = Path(__file__).parent
_to_ll = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)

STYLE = """	<StyleMap id="m_ylw-pushpin">
		<Pair>
			<key>normal</key>
			<styleUrl>#s_ylw-pushpin</styleUrl>
		</Pair>
		<Pair>
			<key>highlight</key>
			<styleUrl>#s_ylw-pushpin_hl</styleUrl>
		</Pair>
	</StyleMap>
	<Style id="s_ylw-pushpin">
		<IconStyle>
			<scale>1.1</scale>
			<Icon>
				<href>http://maps.google.com/mapfiles/kml/pushpin/ylw-pushpin.png</href>
			</Icon>
			<hotSpot x="20" y="2" xunits="pixels" yunits="pixels"/>
		</IconStyle>
		<LineStyle>
			<color>ff7f00aa</color>
			<width>2</width>
		</LineStyle>
		<PolyStyle>
			<color>667f00aa</color>
		</PolyStyle>
	</Style>
"""
HEAD = """<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2" xmlns:kml="http://www.opengis.net/kml/2.2" xmlns:atom="http://www.w3.org/2005/Atom">
<Document>
"""


def ll(x: float, y: float) -> tuple[float, float]:
    lon, lat = _to_ll.transform(E0 + x, N0 + y)
    return round(lon, 8), round(lat, 8)


def rect(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]


def coords(ring, alt=None, sep=" ", two=False):
    out = []
    for x, y in ring:
        lon, lat = ll(x, y)
        a = 0 if alt is None else (alt(x, y) if callable(alt) else alt)
        out.append(f"{lon:.8f},{lat:.8f}" if two else f"{lon:.8f},{lat:.8f},{a:g}" if not callable(alt) else f"{lon:.8f},{lat:.8f},{a:.3f}")
    return sep.join(out) + " "


def polygon(ring, holes=(), mode=None, alt=None, ind="\t\t\t", gxmode=None, sep=" ", two=False):
    t = f"{ind}<Polygon>\n{ind}\t<tessellate>1</tessellate>\n"
    if mode:
        t += f"{ind}\t<altitudeMode>{mode}</altitudeMode>\n"
    if gxmode:
        t += f"{ind}\t<gx:altitudeMode>{gxmode}</gx:altitudeMode>\n"
    t += f"{ind}\t<outerBoundaryIs>\n{ind}\t\t<LinearRing>\n{ind}\t\t\t<coordinates>\n{ind}\t\t\t\t{coords(ring, alt, sep, two)}\n{ind}\t\t\t</coordinates>\n{ind}\t\t</LinearRing>\n{ind}\t</outerBoundaryIs>\n"
    for h in holes:
        t += f"{ind}\t<innerBoundaryIs>\n{ind}\t\t<LinearRing>\n{ind}\t\t\t<coordinates>\n{ind}\t\t\t\t{coords(h, alt, sep, two)}\n{ind}\t\t\t</coordinates>\n{ind}\t\t</LinearRing>\n{ind}\t</innerBoundaryIs>\n"
    return t + f"{ind}</Polygon>\n"


def truth_poly(name, role, ring, holes=()):
    return {"name": name, "role": role, "kind": "polygon", "exterior": [ll(*p) for p in ring], "holes": [[ll(*p) for p in h] for h in holes]}


def ge_pro_testsite() -> None:
    """The shared Google Earth Pro sample's structure, moved onto the test grid.

    The 15.6 m x 11.5 m pit (paper's Fig. 4 example) has edges parallel to the grid
    axes: 156 x 115 cell centres fall inside whatever the offset, so its cut volume
    has no quantisation error beyond the ~1 mm lon/lat rounding.
    """
    pit = rect(5.02, 5.03, 20.62, 16.53)
    ramp = rect(20.62, 5.03, 28.62, 12.03)
    dump = rect(35.03, 5.03, 50.03, 20.03)
    nogo = rect(5.02, 30.03, 28.62, 31.03)

    def ramp_msl(x, y):  # a designed plane, metres above sea level (Google Earth altitudes)
        return 491.5 - 0.15 * (x - 20.62) + 0.02 * (y - 5.03)

    px, py = ll(2.0, 2.0)
    kml = HEAD + "\t<name>Baugrube Testfeld.kml</name>\n" + STYLE
    kml += "\t<Folder>\n\t\t<name>Aushub</name>\n\t\t<open>1</open>\n"
    kml += "\t\t<Placemark>\n\t\t\t<name>dig depth=1.0</name>\n\t\t\t<description>Etappe 1, Sohle 1.0 m unter Terrain</description>\n\t\t\t<styleUrl>#m_ylw-pushpin</styleUrl>\n"
    kml += polygon(pit) + "\t\t</Placemark>\n"
    kml += "\t\t<Placemark>\n\t\t\t<name>dig sloped ramp</name>\n\t\t\t<description>Rampe: Zielhoehe aus den Eckpunkten (absolut, m ue. M.)</description>\n\t\t\t<styleUrl>#m_ylw-pushpin</styleUrl>\n"
    kml += polygon(ramp, mode="absolute", alt=ramp_msl) + "\t\t</Placemark>\n\t</Folder>\n"
    kml += "\t<Folder>\n\t\t<name>dump</name>\n\t\t<Placemark>\n\t\t\t<name>Deponie West</name>\n\t\t\t<styleUrl>#m_ylw-pushpin</styleUrl>\n"
    kml += polygon(dump) + "\t\t</Placemark>\n\t</Folder>\n"
    kml += "\t<Placemark>\n\t\t<name>no-go Zaun</name>\n\t\t<styleUrl>#m_ylw-pushpin</styleUrl>\n" + polygon(nogo, ind="\t\t") + "\t</Placemark>\n"
    kml += f"\t<Placemark>\n\t\t<name>Vermessungspunkt 12</name>\n\t\t<styleUrl>#m_ylw-pushpin</styleUrl>\n\t\t<Point>\n\t\t\t<gx:drawOrder>1</gx:drawOrder>\n\t\t\t<coordinates>{px:.8f},{py:.8f},0</coordinates>\n\t\t</Point>\n\t</Placemark>\n"
    kml += "</Document>\n</kml>\n"
    (HERE / "ge_pro_testsite.kml").write_text(kml, encoding="utf-8")
    truth = [
        truth_poly("dig depth=1.0", "dig", pit),
        truth_poly("dig sloped ramp", "dig", ramp),
        truth_poly("Deponie West", "dump", dump),
        truth_poly("no-go Zaun", "nogo", nogo),
    ]
    truth[1]["vertex_msl"] = [ramp_msl(x, y) for x, y in ramp]
    truth[1]["vertex_xy"] = [(E0 + x, N0 + y) for x, y in ramp]
    (HERE / "ge_pro_testsite.truth.json").write_text(json.dumps(truth, indent=1) + "\n")


def nested() -> None:
    """Nested folders, MultiGeometry, inner boundaries, mixed altitude modes, CDATA, overlaps."""
    pit_a, hole = rect(4.03, 4.07, 22.03, 20.07), rect(10.02, 10.03, 13.02, 13.03)
    pit_b1, pit_b2 = rect(26.02, 4.03, 30.02, 9.03), rect(26.02, 12.03, 30.02, 16.03)
    ramp = rect(32.03, 4.03, 38.03, 12.03)
    heap = rect(38.33, 4.03, 56.03, 16.03)  # 0.3 m from the ramp: the boundary band eats into it
    temp = rect(42.03, 20.03, 56.03, 30.03)
    nodump = rect(50.03, 12.03, 58.03, 24.03)  # over the heap and the temp dump: no-dump wins
    trafo = rect(18.03, 16.03, 24.03, 23.03)  # over pit A: no-go wins
    container = rect(2.03, 30.03, 6.03, 34.03)
    fence = [(8.0, 26.0), (38.0, 26.0), (38.0, 36.0)]
    road = [(0.5, 38.0), (59.5, 38.0)]

    def slope(x, y):
        return 491.0 - 0.1 * (x - 32.03)

    def line(pts, ind):
        return (
            f"{ind}<LineString>\n{ind}\t<tessellate>1</tessellate>\n{ind}\t<coordinates>\n{ind}\t\t{coords(pts)}\n{ind}\t</coordinates>\n{ind}</LineString>\n"
        )

    gps = ll(1.0, 1.0)
    kml = HEAD + "\t<name>Verschachtelt</name>\n" + STYLE
    kml += "\t<gx:Tour>\n\t\t<name>Rundflug</name>\n\t\t<gx:Playlist/>\n\t</gx:Tour>\n"
    kml += "\t<Folder>\n\t\t<name>Baustelle Nord</name>\n"
    kml += "\t\t<Folder>\n\t\t\t<name>dig</name>\n\t\t\t<Folder>\n\t\t\t\t<name>Etappe 1</name>\n"
    kml += "\t\t\t\t<Placemark>\n\t\t\t\t\t<name>Pit A depth=2</name>\n" + polygon(pit_a, [hole], ind="\t\t\t\t\t") + "\t\t\t\t</Placemark>\n"
    kml += "\t\t\t\t<Placemark>\n\t\t\t\t\t<name>Pit B</name>\n\t\t\t\t\t<description><![CDATA[<b>Ziel</b>: elevation = 491.2 m]]></description>\n"
    kml += "\t\t\t\t\t<MultiGeometry>\n" + polygon(pit_b1, mode="clampToGround", ind="\t\t\t\t\t\t")
    kml += polygon(pit_b2, mode="relativeToGround", alt=2.0, ind="\t\t\t\t\t\t") + "\t\t\t\t\t</MultiGeometry>\n\t\t\t\t</Placemark>\n"
    kml += "\t\t\t</Folder>\n"
    kml += "\t\t\t<Placemark>\n\t\t\t\t<name>Rampe</name>\n" + polygon(ramp, mode="absolute", alt=slope, ind="\t\t\t\t") + "\t\t\t</Placemark>\n"
    kml += "\t\t</Folder>\n"
    kml += "\t\t<Folder>\n\t\t\t<name>Deponie</name>\n\t\t\t<Placemark>\n\t\t\t\t<name>Haufen Ost</name>\n"
    kml += '\t\t\t\t<ExtendedData>\n\t\t\t\t\t<Data name="Volumen">\n\t\t\t\t\t\t<value>600</value>\n\t\t\t\t\t</Data>\n\t\t\t\t</ExtendedData>\n'
    kml += polygon(heap, gxmode="clampToSeaFloor", ind="\t\t\t\t") + "\t\t\t</Placemark>\n\t\t</Folder>\n"
    kml += "\t\t<Placemark>\n\t\t\t<name>temp dump</name>\n" + polygon(temp, ind="\t\t\t", sep="\n\t\t\t\t\t\t\t", two=True) + "\t\t</Placemark>\n"
    kml += "\t\t<Placemark>\n\t\t\t<name>No_Dump Zufahrt</name>\n" + polygon(nodump, ind="\t\t\t", sep="\t") + "\t\t</Placemark>\n"
    kml += (
        "\t\t<Folder>\n\t\t\t<name>Sperrzone</name>\n\t\t\t<Placemark>\n\t\t\t\t<name>Trafostation</name>\n"
        + polygon(trafo, ind="\t\t\t\t")
        + "\t\t\t</Placemark>\n\t\t</Folder>\n"
    )
    kml += "\t\t<Placemark>\n\t\t\t<name><![CDATA[Container & Kran <no-go>]]></name>\n\t\t\t<MultiGeometry>\n" + polygon(container, ind="\t\t\t\t")
    kml += f"\t\t\t\t<Point>\n\t\t\t\t\t<coordinates>{ll(4.0, 32.0)[0]:.8f},{ll(4.0, 32.0)[1]:.8f},0</coordinates>\n\t\t\t\t</Point>\n\t\t\t</MultiGeometry>\n\t\t</Placemark>\n"
    kml += "\t\t<Placemark>\n\t\t\t<name>Zaun Süd</name>\n" + line(fence, "\t\t\t") + "\t\t</Placemark>\n"
    kml += "\t\t<Placemark>\n\t\t\t<name>Achse Strasse</name>\n" + line(road, "\t\t\t") + "\t\t</Placemark>\n"
    kml += f"\t\t<Placemark>\n\t\t\t<name>GPS Basis</name>\n\t\t\t<Point>\n\t\t\t\t<coordinates>{gps[0]:.8f},{gps[1]:.8f}</coordinates>\n\t\t\t</Point>\n\t\t</Placemark>\n"
    kml += "\t</Folder>\n</Document>\n</kml>\n"
    (HERE / "nested_multigeometry.kml").write_text(kml, encoding="utf-8")
    truth = [
        truth_poly("Pit A depth=2", "dig", pit_a, [hole]),
        truth_poly("Pit B 1", "dig", pit_b1),
        truth_poly("Pit B 2", "dig", pit_b2),
        truth_poly("Rampe", "dig", ramp),
        truth_poly("Haufen Ost", "dump", heap),
        truth_poly("temp dump", "neutral", temp),
        truth_poly("No_Dump Zufahrt", "nodump", nodump),
        truth_poly("Trafostation", "nogo", trafo),
        truth_poly("Container", "obstacle", container),
        {"name": "Zaun Süd", "role": "obstacle", "kind": "line", "coords": [ll(*p) for p in fence]},
    ]
    (HERE / "nested_multigeometry.truth.json").write_text(json.dumps(truth, indent=1, ensure_ascii=False) + "\n")


def _placemark(name: str, ring, ind: str = "\t\t") -> str:
    return (
        f"{ind}<Placemark>\n{ind}\t<name>{name}</name>\n{ind}\t<styleUrl>#m_ylw-pushpin</styleUrl>\n" + polygon(ring, ind=ind + "\t") + f"{ind}</Placemark>\n"
    )


def _folder(name: str, placemarks: list[str]) -> str:
    return f"\t<Folder>\n\t\t<name>{name}</name>\n" + "".join(placemarks) + "\t</Folder>\n"


def free_text_roles() -> None:
    """Role precedence of names and folders (docs/layers.md, Roles): a name that starts
    with a role beats its folder; a role word inside free text does not."""
    items = [  # (folder, name, expected role, ring)
        ("nodump", "Weg entlang Zaun", "nodump", rect(4.02, 2.02, 55.98, 5.98)),  # 'Zaun' (fence) inside free text
        ("dump", "no-go: gas main", "nogo", rect(42.02, 10.02, 49.98, 19.98)),  # leading role beats the folder
        ("Aushub", "dig depth=1", "dig", rect(10.02, 14.02, 24.98, 29.98)),
        ("dump", "Deponie Nord", "dump", rect(30.02, 30.02, 37.98, 37.98)),
        ("dump", "Haufen", "dump", rect(44.02, 26.02, 53.98, 35.98)),
        ("Hindernis", "Kran", "obstacle", rect(2.02, 30.02, 5.98, 33.98)),
    ]
    kml = HEAD + "\t<name>Rollen aus Namen</name>\n" + STYLE
    for folder, name, _, ring in items:
        kml += _folder(folder, [_placemark(name, ring)])
    kml += "</Document>\n</kml>\n"
    (HERE / "free_text_roles.kml").write_text(kml, encoding="utf-8")
    truth = [truth_poly(name, role, ring) | {"folder": folder} for folder, name, role, ring in items]
    (HERE / "free_text_roles.truth.json").write_text(json.dumps(truth, indent=1, ensure_ascii=False) + "\n")


def graben_leitung() -> None:
    """A trench named as site crews name it, with the only dump 70 m away: beyond any
    lane extension, so `sitemap plan` fails on the dumping constraint of this area.
    Test grid: x 0..130 m, y 0..50 m."""
    kml = HEAD + "\t<name>Leitungsbau</name>\n" + STYLE
    kml += _folder("Aushub", [_placemark("Graben Leitung depth=1.0", rect(10.02, 20.02, 25.58, 31.48))])
    kml += _folder("Deponie", [_placemark("Deponie Ost", rect(96.02, 20.02, 103.98, 31.48))])
    kml += "</Document>\n</kml>\n"
    (HERE / "graben_leitung.kml").write_text(kml, encoding="utf-8")


if __name__ == "__main__":
    ge_pro_testsite()
    nested()
    free_text_roles()
    graben_leitung()
