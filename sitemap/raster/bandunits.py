"""terrain.tif's bands, in file order, and their GDAL units (``gdalinfo`` and QGIS show them beside each band)."""

from __future__ import annotations

BANDS = (
    "elevation",
    "ground",
    "elevation_min",
    "elevation_max",
    "count",
    "stddev",
    "slope",
    "step",
    "roughness",
    "height_above_ground",
    "traversable",
    "filled",
)

# Bands that are heights or height differences, in the grid's height unit.
HEIGHT_BANDS = ("elevation", "ground", "elevation_min", "elevation_max", "stddev", "step", "roughness", "height_above_ground")
OTHER_UNITS = {"slope": "degree", "count": "points", "traversable": "1 traversable, 0 not", "filled": "1 filled, 0 measured"}


def unit_symbol(name: str) -> str:
    """A CRS unit name as GDAL tools print it: 'metre' -> 'm'; other units keep their name."""
    return "m" if name.lower() in ("metre", "meter", "m") else name


def terrain_units(height_unit: str = "metre") -> dict[str, str]:
    """Band name -> unit for the bands of :data:`BANDS`."""
    h = unit_symbol(height_unit)
    return {**{b: h for b in HEIGHT_BANDS}, **OTHER_UNITS}
