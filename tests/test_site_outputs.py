"""Outputs that open cleanly: terrain.tif and site.tif are valid COGs with band units
and the right stage tag, the mask has a colour table in the paper's Fig. 4 colours and
every picture and KML uses that one palette, plan errors name the drawn placemark, and
the layers template plans as written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from defusedxml.ElementTree import parse as safe_parse
from pyproj import CRS
from rio_cogeo.cogeo import cog_validate
from shapely.geometry import box, shape
from typer.testing import CliRunner

from pipelines.cli import app
from sitemap.grid import SiteGrid

DATA = Path(__file__).parent / "data" / "kml"
E0, N0 = 466000.0, 5251000.0
# Paper Fig. 4, written out here as the independent truth: code -> RGB.
FIG4 = {1: (0x8E, 0x44, 0xAD), 2: (0x2C, 0xA0, 0x2C), 3: (0x8F, 0xD3, 0xF4), 4: (0xD6, 0x27, 0x28), 5: (0x1A, 0x23, 0x7E), 6: (0xF0, 0x80, 0x80)}


def cli(*args: str):
    return CliRunner().invoke(app, list(args))


def flat_terrain(d: Path, width: float, height: float, res: float, building: tuple[float, float, float, float] | None = None) -> Path:
    """Flat terrain at 540 m from (E0, N0); ``building`` (x0, y0, x1, y1 from E0, N0) is 6 m high and not traversable."""
    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (E0, N0, E0 + width, N0 + height), res)
    X, Y = g.cell_centers()
    elev = np.full(g.shape, 540.0)
    trav = np.ones(g.shape)
    if building is not None:
        x0, y0, x1, y1 = building
        inside = (X > E0 + x0) & (X < E0 + x1) & (Y > N0 + y0) & (Y < N0 + y1)
        elev[inside] += 6.0
        trav[inside] = 0.0
    g["elevation"] = elev.astype(np.float32)
    g["ground"] = np.full(g.shape, 540.0, np.float32)
    g["traversable"] = trav.astype(np.float32)
    g.write(d / "terrain.tif")
    return d


def test_rasterize_writes_a_valid_cog_with_units_and_stage_tag(tmp_path):
    from test_raster_site import AnalyticSite, make_cloud, write_ecef_laz

    site = AnalyticSite()
    laz = write_ecef_laz(tmp_path / "map.laz", make_cloud(site, density=60.0, seed=5), site.frame)
    r = cli("rasterize", str(laz), "--site", str(tmp_path), "--quiet", "-j", "1")
    assert r.exit_code == 0, r.output
    tif = tmp_path / "terrain.tif"
    valid, errors, _ = cog_validate(str(tif))
    assert valid and not errors
    with rasterio.open(tif) as src:
        units = dict(zip(src.descriptions, src.units))
        assert src.tags()["sitemap_stage"] == "rasterize"
    assert units["elevation"] == "m" and units["ground"] == "m" and units["slope"] == "degree"


def test_cog_of_a_larger_grid_has_overviews_band_interleave_and_keeps_names_and_units(tmp_path):
    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (E0, N0, E0 + 70.0, N0 + 60.0), 0.1)  # 700 x 600 cells
    X, Y = g.cell_centers()
    g["elevation"] = (540.0 + 0.01 * (X - E0)).astype(np.float32)
    g["slope"] = np.full(g.shape, 0.57, np.float32)
    g.units.update({"elevation": "m", "slope": "degree"})
    g.tags["sitemap_stage"] = "rasterize"
    g.write(tmp_path / "t.tif", cog=True)
    valid, errors, warnings = cog_validate(str(tmp_path / "t.tif"))
    assert valid and not errors and not warnings
    with rasterio.open(tmp_path / "t.tif") as src:
        assert src.overviews(1) == [2, 4] and src.tags(ns="IMAGE_STRUCTURE")["INTERLEAVE"] == "BAND"
        assert src.descriptions == ("elevation", "slope") and src.units == ("m", "degree")
        assert src.tags()["sitemap_stage"] == "rasterize"
        assert np.array_equal(src.read(1), g["elevation"])
        # Overviews are averages of the full-resolution cells (a plane averages to itself).
        ov = src.read(1, out_shape=(300, 350))
    assert np.allclose(ov, 540.0 + 0.01 * (X[::2, ::2] + 0.05 - E0), atol=2e-3)
    assert not list(tmp_path.glob(".*"))  # no temporary left


def test_site_tif_cog_mask_colour_table_and_one_palette(tmp_path):
    site = flat_terrain(tmp_path / "site", 60.0, 40.0, 0.1)
    r = cli("layers", str(DATA / "nested_multigeometry.kml"), "--site", str(site), "--quiet")
    assert r.exit_code == 0, r.output
    for name in ("site.tif", "site_mask.tif"):
        valid, errors, _ = cog_validate(str(site / name))
        assert valid and not errors, (name, errors)
    with rasterio.open(site / "site.tif") as src:
        names = list(src.descriptions)
        mask = src.read(names.index("excavation_mask") + 1)
        dig_id = src.read(names.index("dig_id") + 1)
        tags = src.tags()
        units = dict(zip(names, src.units))
    assert tags["sitemap_stage"] == "layers"
    assert units["elevation"] == "m" and units["target_elevation"] == "m" and units["dump_sdf"] == "m"
    # dig_id numbers the dig placemarks; dig_names gives their names as drawn, targets stripped.
    dig_names = json.loads(tags["dig_names"])
    assert set(dig_names.values()) >= {"Pit A", "Pit B"}
    assert np.all((dig_id > 0) == (mask == 1))
    with rasterio.open(site / "site_mask.tif") as src:
        assert src.count == 1 and src.dtypes[0] == "uint8" and src.descriptions[0] == "excavation_mask"
        assert np.array_equal(src.read(1), mask.astype(np.uint8))
        table = src.colormap(1)
    for code, rgb in FIG4.items():
        assert table[code][:3] == rgb and table[code][3] == 255
    assert table[0][:3] == (255, 255, 255)  # outside: white (a TIFF palette has no alpha)
    # plan.png and site_layers.kml draw the mask in the same colours.
    from planning.io.plan_png import MASK_COLOURS

    assert {c: MASK_COLOURS[c][1].lower() for c in FIG4} == {c: "#{:02x}{:02x}{:02x}".format(*rgb) for c, rgb in FIG4.items()}
    ns = "{http://www.opengis.net/kml/2.2}"
    root = safe_parse(str(site / "site_layers.kml")).getroot()
    folder_colour = {}
    for folder in root.iter(f"{ns}Folder"):
        colour = next((e.text for e in folder.iter(f"{ns}PolyStyle") for e in e.iter(f"{ns}color")), None)
        folder_colour[folder.findtext(f"{ns}name")] = colour
    for label, code in (("dig", 1), ("permanent dump", 2), ("no-go / obstacle", 4), ("no-dump", 6)):
        aabbggrr = folder_colour[label]
        assert (int(aabbggrr[6:8], 16), int(aabbggrr[4:6], 16), int(aabbggrr[2:4], 16)) == FIG4[code], label


def test_plan_error_names_the_placemark_not_the_area_number(tmp_path):
    site = flat_terrain(tmp_path / "site", 130.0, 50.0, 0.2)
    r = cli("layers", str(DATA / "graben_leitung.kml"), "--site", str(site), "--quiet")
    assert r.exit_code == 0, r.output
    r = cli("plan", "--site", str(site), "--quiet")
    assert r.exit_code == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert '"Graben Leitung"' in lines[0] and "dumping" in lines[0] and "area 0" not in lines[0]
    assert not (site / "plan").exists()


@pytest.mark.parametrize("building", [None, (35.0, 15.0, 75.0, 55.0)])
def test_template_plans_as_written_on_the_site_it_was_made_for(tmp_path, building):
    # A building in the middle of the map: where a layout by fractions of the extent
    # puts the dig area. The template must go onto open ground and plan as written.
    site = flat_terrain(tmp_path / "site", 110.0, 70.0, 0.2, building)
    assert cli("layers", "--template", "--site", str(site)).exit_code == 0
    r = cli("layers", str(site / "layers_template.kml"), "--site", str(site), "--quiet")
    assert r.exit_code == 0, r.output
    r = cli("plan", "--site", str(site), "--quiet")
    assert r.exit_code == 0, r.output
    plan = json.loads((site / "plan" / "plan.json").read_text())
    assert plan["base_poses"] and plan["metrics"]["coverage"] >= 0.99
    if building is not None:
        b = box(E0 + building[0], N0 + building[1], E0 + building[2], N0 + building[3])
        for area in plan["areas"]:
            assert not shape(area["polygon"]).intersects(b)


def test_plan_warnings_name_the_placemark_beside_the_area_number():
    from shapely.geometry import box as sbox

    from pipelines.plan import name_areas_in_warnings
    from planning.plan import Area

    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (E0, N0, E0 + 20.0, N0 + 10.0), 0.5)
    X, _ = g.cell_centers()
    g["dig_id"] = np.where(X < E0 + 10.0, 1, 2).astype(np.float32)
    g.tags["dig_names"] = json.dumps({"1": "Grube West", "2": "Grube Ost"})

    class P:  # the two attributes the function reads
        areas = [Area(id=0, polygon=sbox(E0 + 1, N0 + 1, E0 + 9, N0 + 9), theta=0.0, main_axis=0.0)]
        warnings = ["area 0: 2 base pose(s) may stand on ground an earlier pose can dig", "site-wide note"]

    assert name_areas_in_warnings(P, g) == ['area 0 ("Grube West"): 2 base pose(s) may stand on ground an earlier pose can dig', "site-wide note"]
