"""One palette for the excavation mask: the colours of the paper's Fig. 4.

Used by everything that draws the mask (site.png, plan.png, site_layers.kml, the
layers template) and by the colour table of site_mask.tif, so a code looks the same
in every file a user opens.
"""

from __future__ import annotations

from sitemap.layers.roles import MaskCode

# Paper Fig. 4: violet dig, green dump, light blue neutral, red no-go, dark blue boundary;
# no-dump is a lighter red, so it stays apart from no-go.
COLORS: dict[MaskCode, str] = {
    MaskCode.DIG: "#8e44ad",
    MaskCode.DUMP: "#2ca02c",
    MaskCode.NEUTRAL: "#8fd3f4",
    MaskCode.NOGO: "#d62728",
    MaskCode.BOUNDARY: "#1a237e",
    MaskCode.NODUMP: "#f08080",
}
LABELS: dict[MaskCode, str] = {
    MaskCode.OUTSIDE: "outside",
    MaskCode.DIG: "dig",
    MaskCode.DUMP: "permanent dump",
    MaskCode.NEUTRAL: "neutral (temporary dump)",
    MaskCode.NOGO: "no-go / obstacle",
    MaskCode.BOUNDARY: "boundary (no dump)",
    MaskCode.NODUMP: "no-dump",
}


def rgb(hex_color: str) -> tuple[int, int, int]:
    return int(hex_color[1:3], 16), int(hex_color[3:5], 16), int(hex_color[5:7], 16)


def color_table() -> dict[int, tuple[int, int, int, int]]:
    """GDAL colour table of the mask codes 0-6. A TIFF palette has no alpha, so 0
    (outside, no constraint) is white rather than transparent."""
    table = {int(MaskCode.OUTSIDE): (255, 255, 255, 255)}
    table.update({int(code): (*rgb(c), 255) for code, c in COLORS.items()})
    return table


__all__ = ["COLORS", "LABELS", "color_table", "rgb"]
