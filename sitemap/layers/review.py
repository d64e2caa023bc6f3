"""Review renderings of the merged layers in the colours of the paper's Fig. 4.

``site_png`` draws the excavation mask over a hillshade of today's surface
(matplotlib); ``site_kml`` vectorises the mask (rasterio.features.shapes) into one
Google Earth folder a role, plus the drawn dig outlines with their targets and
volumes (simplekml). Both return bytes/text; the stage writes them atomically.
"""

from __future__ import annotations

import io

import numpy as np

from sitemap.grid import SiteGrid
from sitemap.layers.palette import COLORS, LABELS
from sitemap.layers.palette import rgb as _rgb
from sitemap.layers.roles import MaskCode


def site_png(site: SiteGrid, labels: list[tuple[str, float, float]] | None = None, title: str = "") -> bytes:
    """PNG bytes; ``labels`` are (text, x, y) in the grid CRS, e.g. cut volumes on the dig areas."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource
    from matplotlib.patches import Patch

    # A figure ~1000 px wide shows no more than that: thin big grids first (nearest cell).
    step = max(1, int(np.ceil(max(site.shape) / 1500)))
    mask = np.asarray(site["excavation_mask"])[::step, ::step].astype(np.int64)
    elev = np.asarray(site["elevation"], dtype=np.float64)[::step, ::step]
    x0, y0, x1, y1 = site.bounds
    extent = (x0 - x0, x1 - x0, y0 - y0, y1 - y0)  # metres from the map's south-west corner
    rows, cols = mask.shape
    width = 9.0
    height = float(np.clip(width * rows / max(cols, 1), 3.0, 14.0))
    fig, ax = plt.subplots(figsize=(width, height + 1.2), dpi=120)
    if np.isfinite(elev).any():
        filled = np.where(np.isfinite(elev), elev, np.nanmin(elev))
        shade = LightSource(azdeg=315, altdeg=45).hillshade(filled, dx=site.resolution * step, dy=site.resolution * step, vert_exag=3.0)
        shade = np.where(np.isfinite(elev), shade, 1.0)
        ax.imshow(shade, cmap="gray", vmin=0, vmax=1, extent=extent, interpolation="nearest")
    rgba = np.zeros((rows, cols, 4))
    for code, color in COLORS.items():
        r, g, b = _rgb(color)
        rgba[mask == code] = (r / 255, g / 255, b / 255, 0.8)
    ax.imshow(rgba, extent=extent, interpolation="nearest")
    for text, x, y in labels or []:
        ax.annotate(text, (x - x0, y - y0), ha="center", va="center", fontsize=8, color="white", fontweight="bold")
    present = [c for c in COLORS if (mask == c).any()]
    ax.legend(
        handles=[Patch(color=COLORS[c], label=LABELS[c]) for c in present], loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=8, frameon=False
    )
    ax.set_xlabel(f"east (m) from {x0:.1f}")
    ax.set_ylabel(f"north (m) from {y0:.1f}")
    ax.set_title(title or f"site layers — {site.crs.name}", fontsize=10)
    ax.set_aspect("equal")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def site_kml(site: SiteGrid, dig: list[dict], dig_geometries: list, name: str = "sitemap layers") -> str:
    """The merged mask as polygons a role, and the drawn dig outlines with target and volume."""
    import shapely
    import simplekml
    from rasterio.features import shapes
    from shapely.geometry import shape

    from sitemap.georef import transformer

    to_wgs84 = transformer(site.crs.to_wkt(), "EPSG:4326")

    def lonlat(ring) -> list[tuple[float, float]]:
        xy = np.asarray(ring.coords)
        lon, lat = to_wgs84.transform(xy[:, 0], xy[:, 1])
        return list(zip(np.round(lon, 9).tolist(), np.round(lat, 9).tolist()))

    kml = simplekml.Kml(name=name)
    kml.document.description = "Excavation mask of site.tif (codes: 1 dig, 2 dump, 3 neutral, 4 no-go, 5 boundary, 6 no-dump)"
    mask = np.asarray(site["excavation_mask"]).astype(np.uint8)
    for code, color in COLORS.items():
        sel = mask == code
        if not sel.any():
            continue
        style = simplekml.Style()
        r, g, b = _rgb(color)
        style.polystyle.color = simplekml.Color.rgb(r, g, b, 150)
        style.linestyle.color = simplekml.Color.rgb(r, g, b, 255)
        style.linestyle.width = 1
        folder = kml.newfolder(name=LABELS[code])
        for geom, _ in shapes(sel.astype(np.uint8), mask=sel, transform=site.transform):
            poly = shape(geom).simplify(site.resolution / 2, preserve_topology=True)
            for part in shapely.get_parts(poly):
                if part.geom_type != "Polygon" or part.is_empty:
                    continue
                pm = folder.newpolygon(name=LABELS[code], outerboundaryis=lonlat(part.exterior), innerboundaryis=[lonlat(i) for i in part.interiors])
                pm.altitudemode = simplekml.AltitudeMode.clamptoground
                pm.style = style
    if dig:
        outline = simplekml.Style()
        outline.polystyle.fill = 0
        outline.linestyle.color = simplekml.Color.rgb(*_rgb(COLORS[MaskCode.DIG]), 255)
        outline.linestyle.width = 3
        folder = kml.newfolder(name="dig areas as drawn")
        for d, geom in zip(dig, dig_geometries):
            t = d["target"]
            text = ", ".join(f"{k}: {v}" for k, v in t.items())
            for part in shapely.get_parts(geom):
                if part.geom_type != "Polygon":
                    continue
                pm = folder.newpolygon(
                    name=d["name"],
                    description=f"cut {d['cut_volume_m3']:.1f} m³ over {d['area_m2']:.1f} m²; target {text}",
                    outerboundaryis=lonlat(part.exterior),
                    innerboundaryis=[lonlat(i) for i in part.interiors],
                )
                pm.altitudemode = simplekml.AltitudeMode.clamptoground
                pm.style = outline
    return kml.kml()
