"""``sitemap layers --template``: a ready example design that plans as written.

One polygon of each role (dig with ``depth=1.0``, dump, neutral, nodump, nogo,
obstacle), a fence line and a reference point, in folders named by role as Google
Earth users organise them. The layout is placed on the largest square of drivable
ground the terrain has (elevation data and, where the band exists, traversable):
the dig square in its middle, the temporary dump 3 m to one side and the dump 8 m to
the other (a lane ends at the dump: its last stand digs the pit's edge standing clear
of the dump and reaches it with its back zones), no-dump beyond the north
edge, no-go and the obstacle in the southern corners and the fence along the south,
all at least 3 m from the dig area so the machine's footprint fits between them.
(Placed by fractions of the map's extent instead, the dig area would land on the
buildings and scan gaps of a real site, where nothing can be planned.) Written with
simplekml; it parses back with this package's own reader.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sitemap.grid import SiteGrid
from sitemap.layers.palette import COLORS
from sitemap.layers.palette import rgb as _rgb
from sitemap.layers.roles import MaskCode

HOW_TO = (
    "Edit in Google Earth Pro, then run: sitemap layers THIS.kml --site DIR. "
    "A polygon's role is a word in its name or its folder's name: dig, dump, neutral (temp dump), nodump, nogo, obstacle (fence). "
    "A dig target is written in the name or description as depth=<m> (below today's ground) or elevation=<m> "
    "(above sea level, like Google Earth's altitudes), or given by absolute vertex altitudes for a sloped floor."
)

GAP_M = 3.0  # between the dig area and every other area: the footprint with margin (3.6 m wide) stands there
# The dump: the lane's last stand (planning's dumping constraint) digs the pit's edge
# with its front zone (r_min 4.5 m) and stands with its footprint and margin (2.8 m)
# clear of the dump, whose near part its back zones (up to 7.5 m) still reach.
DUMP_GAP_M = 8.0
SIDE_M = 6.0  # depth of the areas beside the dig area
DIG_MAX_M = 24.0  # a template pit, not a plan of the whole site
DIG_MIN_M = 6.0
AROUND_M = DUMP_GAP_M + SIDE_M + 1.0  # what the layout needs beyond the dig area on every side


@dataclass(frozen=True)
class Layout:
    """Where the template goes: the centre (grid CRS) and side of its dig square, in metres."""

    x: float
    y: float
    dig_m: float
    free_m: float  # half-side of the drivable square found around (x, y)


def drivable(terrain: SiteGrid) -> np.ndarray:
    """Cells a machine can stand on today: elevation data and, where known, traversable."""
    ok = np.isfinite(np.asarray(terrain["elevation"], dtype=np.float64)) if "elevation" in terrain else np.ones(terrain.shape, bool)
    if "traversable" in terrain:
        ok &= np.asarray(terrain["traversable"], dtype=np.float64) >= 0.5
    return ok


def layout(terrain: SiteGrid) -> Layout:
    """The centre of the largest square of drivable ground (chessboard distance transform)
    and the dig square that leaves :data:`AROUND_M` of it on every side."""
    ok = np.pad(drivable(terrain), 1, constant_values=False)  # off the map is not drivable
    dist = ndimage.distance_transform_cdt(ok, metric="chessboard")[1:-1, 1:-1]
    r, c = np.unravel_index(int(np.argmax(dist)), dist.shape)
    free = max(0.0, (float(dist[r, c]) - 0.5) * terrain.resolution)  # half-side of the square around the cell centre
    x, y = terrain.xy(np.array([r]), np.array([c]))
    dig = float(np.clip(2.0 * (free - AROUND_M), DIG_MIN_M, DIG_MAX_M))
    return Layout(float(x[0]), float(y[0]), dig, free)


def template_kml(terrain: SiteGrid, name: str = "sitemap design template", lay: Layout | None = None) -> str:
    import simplekml

    from sitemap.georef import transformer

    to_wgs84 = transformer(terrain.crs.to_wkt(), "EPSG:4326")
    lay = lay or layout(terrain)
    h = lay.dig_m / 2
    near, far = h + GAP_M, h + GAP_M + SIDE_M
    dump_near = h + DUMP_GAP_M

    def at(u: float, v: float) -> tuple[float, float]:
        lon, lat = to_wgs84.transform(lay.x + u, lay.y + v)
        return round(float(lon), 9), round(float(lat), 9)

    # (folder, name, colour, (x0, y0, x1, y1) in metres from the layout's centre)
    areas = [
        ("dig", "dig depth=1.0", MaskCode.DIG, (-h, -h, h, h)),
        ("dump", "dump (permanent)", MaskCode.DUMP, (dump_near, -h, dump_near + SIDE_M, h)),
        ("neutral", "neutral (temporary dump)", MaskCode.NEUTRAL, (-far, -h, -near, h)),
        ("nodump", "nodump", MaskCode.NODUMP, (-h, near, h, near + SIDE_M * 2 / 3)),
        ("nogo", "nogo", MaskCode.NOGO, (near, -far, far, -near)),
        ("obstacle", "obstacle", MaskCode.NOGO, (-far, -far, -far + SIDE_M / 2, -far + SIDE_M / 2)),
    ]
    kml = simplekml.Kml(name=name)
    kml.document.description = HOW_TO
    folders = {}
    for folder, label, code, (u0, v0, u1, v1) in areas:
        fol = folders.get(folder) or kml.newfolder(name=folder)
        folders[folder] = fol
        ring = [at(u0, v0), at(u1, v0), at(u1, v1), at(u0, v1), at(u0, v0)]
        pm = fol.newpolygon(name=label, outerboundaryis=ring)
        pm.altitudemode = simplekml.AltitudeMode.clamptoground
        pm.tessellate = 1
        r, g, b = _rgb(COLORS[code])
        pm.style.polystyle.color = simplekml.Color.rgb(r, g, b, 110)
        pm.style.linestyle.color = simplekml.Color.rgb(r, g, b, 255)
        pm.style.linestyle.width = 2
    fence = folders["obstacle"].newlinestring(name="fence", coords=[at(-far + SIDE_M / 2 + 1.0, -far + 0.5), at(-near, -far + 0.5)])
    fence.description = "A line named fence/obstacle/nogo becomes a no-go strip of layers.fence_width (0.3 m)."
    fence.altitudemode = simplekml.AltitudeMode.clamptoground
    fence.tessellate = 1
    fence.style.linestyle.color = simplekml.Color.rgb(*_rgb(COLORS[MaskCode.NOGO]), 255)
    fence.style.linestyle.width = 3
    mark = kml.newpoint(name="reference mark", coords=[at(0.0, 0.0)])
    mark.description = "Points are reference marks: listed in layers_report.json, otherwise ignored."
    return kml.kml()
