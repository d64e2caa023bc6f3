"""CRS helpers of the rasterize input: units of a CRS, its horizontal part, compound and
re-unitted vertical CRSs, and parsing a user's CRS text. pyproj only."""

from __future__ import annotations

from dataclasses import dataclass

from pyproj import CRS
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


def parse_user_crs(text: str, param: str = "crs") -> CRS:
    try:
        return CRS.from_user_input(text.strip())
    except (CRSError, TypeError, ValueError) as exc:
        raise SitemapError(f"{param}: not a CRS that PROJ knows ({str(exc).splitlines()[0]})", param=param) from None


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


def same_crs(a: CRS, b: CRS) -> bool:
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


def horizontal_crs(crs: CRS) -> CRS:
    """The horizontal part of a compound CRS (what the GeoTIFF georeferencing carries)."""
    if crs.is_compound:
        return crs.sub_crs_list[0]
    return crs


def is_metric_projected(crs: CRS) -> bool:
    crs = horizontal_crs(crs)
    return crs.is_projected and all(abs(a.unit_conversion_factor - 1.0) < 1e-12 for a in crs.axis_info[:2])


def to_2d(crs: CRS) -> CRS:
    return crs.to_2d() if hasattr(crs, "to_2d") else crs
