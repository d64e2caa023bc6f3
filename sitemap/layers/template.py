"""``sitemap layers --template``: a ready example design fitted to the site's extent.

One polygon of each role (dig with ``depth=1.0``, dump, neutral, nodump, nogo,
obstacle), a fence line and a reference point, laid out over the part of the map
that has terrain data, in folders named by role as Google Earth users organise
them. Written with simplekml; it parses back with this package's own reader.
"""

from __future__ import annotations

import numpy as np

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

# (folder, name, role colour, (u0, v0, u1, v1)) in fractions of the data extent.
_AREAS = [
    ("dig", "dig depth=1.0", MaskCode.DIG, (0.35, 0.35, 0.65, 0.65)),
    ("dump", "dump (permanent)", MaskCode.DUMP, (0.05, 0.30, 0.25, 0.70)),
    ("neutral", "neutral (temporary dump)", MaskCode.NEUTRAL, (0.75, 0.30, 0.95, 0.70)),
    ("nodump", "nodump", MaskCode.NODUMP, (0.30, 0.76, 0.70, 0.92)),
    ("nogo", "nogo", MaskCode.NOGO, (0.30, 0.06, 0.70, 0.18)),
    ("obstacle", "obstacle", MaskCode.NOGO, (0.05, 0.05, 0.12, 0.12)),
]


def data_extent(terrain: SiteGrid) -> tuple[float, float, float, float]:
    """Bounds (xmin, ymin, xmax, ymax) of the cells with elevation data, else of the whole grid."""
    if "elevation" in terrain:
        ok = np.isfinite(np.asarray(terrain["elevation"], dtype=np.float64))
        if ok.any():
            rows, cols = np.nonzero(ok)
            res = terrain.resolution
            xs, ys = terrain.xy(np.array([rows.max(), rows.min()]), np.array([cols.min(), cols.max()]))
            return float(xs[0] - res / 2), float(ys[0] - res / 2), float(xs[1] + res / 2), float(ys[1] + res / 2)
    return terrain.bounds


def template_kml(terrain: SiteGrid, name: str = "sitemap design template") -> str:
    import simplekml

    from sitemap.georef import transformer

    to_wgs84 = transformer(terrain.crs.to_wkt(), "EPSG:4326")
    x0, y0, x1, y1 = data_extent(terrain)

    def at(u: float, v: float) -> tuple[float, float]:
        lon, lat = to_wgs84.transform(x0 + u * (x1 - x0), y0 + v * (y1 - y0))
        return round(float(lon), 9), round(float(lat), 9)

    kml = simplekml.Kml(name=name)
    kml.document.description = HOW_TO
    folders = {}
    for folder, label, code, (u0, v0, u1, v1) in _AREAS:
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
    fence = folders["obstacle"].newlinestring(name="fence", coords=[at(0.30, 0.24), at(0.70, 0.24)])
    fence.description = "A line named fence/obstacle/nogo becomes a no-go strip of layers.fence_width (0.3 m)."
    fence.altitudemode = simplekml.AltitudeMode.clamptoground
    fence.tessellate = 1
    fence.style.linestyle.color = simplekml.Color.rgb(*_rgb(COLORS[MaskCode.NOGO]), 255)
    fence.style.linestyle.width = 3
    mark = kml.newpoint(name="reference mark", coords=[at(0.5, 0.5)])
    mark.description = "Points are reference marks: listed in layers_report.json, otherwise ignored."
    return kml.kml()
