"""terrain.png: hillshade of the top surface with traversability overlaid and a scale bar.

Drawn with NumPy + Pillow rather than matplotlib: importing pyplot and laying out a
figure cost ~0.6 s, as much as gridding a million points, for a picture that is one
pixel per cell plus a legend. The hillshade is the usual one (gdaldem / matplotlib
``LightSource``: sun at azimuth 315 deg, 45 deg up, gradients by central
differences); it is a few lines of NumPy, so no library is pulled in for it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitemap.grid import SiteGrid
from sitemap.io.atomic import atomic_path

MAX_PIXELS = 2000  # longest side of the picture; larger grids are decimated
MIN_PIXELS = 800  # smaller grids are enlarged (nearest neighbour) to about this
GREEN, RED, GREY = (44, 160, 44), (214, 39, 40), (221, 221, 221)
ALPHA = 0.35  # overlay opacity


def hillshade(z: np.ndarray, res: float, azimuth: float = 315.0, altitude: float = 45.0) -> np.ndarray:
    """Illumination 0..1 of the surface ``z`` (rows north to south, cell ``res``); NaN stays NaN."""
    dzdr, dzdc = np.gradient(z, res)
    # Rows run south, so the northward slope is -dz/drow.
    az, alt = np.radians(90.0 - azimuth), np.radians(altitude)
    dx, dy = dzdc, -dzdr
    norm = np.sqrt(1.0 + dx * dx + dy * dy)
    shade = (np.sin(alt) - np.cos(alt) * (dx * np.cos(az) + dy * np.sin(az))) / norm
    return np.clip(shade, 0.0, 1.0)


def _nice_length(width_m: float) -> float:
    """A round length (1, 2 or 5 x 10^k m) no longer than a quarter of ``width_m``."""
    nice = 10 ** np.floor(np.log10(max(width_m / 5, 1e-3)))
    for f in (5, 2, 1):
        if f * nice <= width_m / 4:
            return float(f * nice)
    return float(nice)


def render_terrain(grid: SiteGrid, path: str | Path, unit_name: str = "metre", metres_per_unit: float = 1.0, title: str | None = None) -> Path:
    from PIL import Image, ImageDraw, ImageFont

    elev = np.asarray(grid["elevation"], dtype=np.float64)
    trav = np.asarray(grid["traversable"])
    step = max(1, int(np.ceil(max(elev.shape) / MAX_PIXELS)))
    elev, trav = elev[::step, ::step], trav[::step, ::step]
    res = grid.resolution * step
    known = np.isfinite(elev)
    base = np.where(known, elev, np.nanmin(elev) if known.any() else 0.0)
    shade = hillshade(base, res)

    grey = shade * 255.0
    go = trav > 0
    # One channel at a time: a third of the temporaries of an (rows, cols, 3) float stack.
    rgb = np.empty(shade.shape + (3,), dtype=np.uint8)
    for c in range(3):
        mixed = (1 - ALPHA) * grey + ALPHA * np.where(go, float(GREEN[c]), float(RED[c]))
        rgb[..., c] = np.where(known, np.clip(np.rint(mixed), 0, 255), GREY[c])
    img = Image.fromarray(rgb, "RGB")
    zoom = max(1, -(-MIN_PIXELS // max(1, max(elev.shape))))
    if zoom > 1:
        img = img.resize((img.width * zoom, img.height * zoom), Image.Resampling.NEAREST)
    px_per_unit = zoom / res  # picture pixels per CRS unit

    font = ImageFont.load_default(size=14)
    margin_top, margin_bottom = 26, 30
    canvas = Image.new("RGB", (img.width, img.height + margin_top + margin_bottom), "white")
    canvas.paste(img, (0, margin_top))
    draw = ImageDraw.Draw(canvas)
    x0, y1 = grid.transform.c, grid.transform.f
    rows = elev.shape[0]
    draw.text((6, 5), title or f"terrain ({grid.crs.name})", fill="black", font=font)

    # Scale bar (lower left, under the picture), labelled in metres.
    width_m = elev.shape[1] * res * metres_per_unit
    bar_m = _nice_length(width_m)
    bar_px = max(1, int(round(bar_m / metres_per_unit * px_per_unit)))
    yb = margin_top + img.height + 8
    draw.rectangle((8, yb, 8 + bar_px, yb + 6), fill="black")
    draw.text((14 + bar_px, yb - 4), f"{bar_m:g} m", fill="black", font=font)
    origin = f"origin (lower left) {x0:.1f}, {y1 - rows * res:.1f} [{unit_name}]"
    # Legend (lower right).
    x = canvas.width - 8
    for label, colour_ in (("no data", GREY), ("not traversable", RED), ("traversable", GREEN)):
        w = int(draw.textlength(label, font=font))
        x -= w
        draw.text((x, yb - 4), label, fill="black", font=font)
        x -= 16
        draw.rectangle((x, yb - 2, x + 11, yb + 9), fill=colour_, outline="black")
        x -= 12
    ow = int(draw.textlength(origin, font=font))
    if 8 + bar_px + 70 + ow < x:
        draw.text((x - ow - 10, yb - 4), origin, fill="dimgray", font=font)
    path = Path(path)
    with atomic_path(path) as tmp:
        canvas.save(tmp, format="PNG", compress_level=3)  # level 3: a quarter of the time of the default 6, ~10 % larger
    return path
