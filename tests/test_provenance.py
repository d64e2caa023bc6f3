"""Provenance and staleness (issue 17 item 4): outputs record the content hashes of their
inputs; `sitemap run` re-runs what a changed input makes stale, not what a touched one
does; a failed stage leaves no output made for other inputs.

The truth: sha256 computed here with hashlib over the files' bytes, dig areas computed
here with shapely from the polygons the test writes, and the stages that ran read from
run's own output lines.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
from pyproj import CRS, Transformer
from shapely.geometry import Polygon
from typer.testing import CliRunner

from pipelines.cli import app
from pipelines.provenance import default_settings
from pipelines.site import SiteDir, write_report
from sitemap.grid import SiteGrid
from sitemap.provenance import TIFF_TAG, digest, record

E0, N0 = 466000.0, 5251000.0  # UTM 32N
TO_LL = Transformer.from_crs(32632, 4326, always_xy=True)


def _kml(placemarks: list[tuple[str, list[tuple[float, float]]]]) -> str:
    """A KML of polygons given in UTM metres relative to (E0, N0)."""
    marks = []
    for name, ring in placemarks:
        coords = " ".join("{:.9f},{:.9f},0".format(*TO_LL.transform(E0 + x, N0 + y)) for x, y in ring + ring[:1])
        marks.append(
            f"<Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing><coordinates>{coords}"
            "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        )
    return '<?xml version="1.0" encoding="UTF-8"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document>' + "".join(marks) + "</Document></kml>"


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


DUMP = ("dump", _rect(2.0, 28.0, 14.0, 38.0))
DIG_A = _rect(10.0, 8.0, 24.0, 20.0)
DIG_B = _rect(20.0, 6.0, 32.0, 24.0)
DIG_NO_GROUND = _rect(66.0, 10.0, 78.0, 22.0)  # over the part of the terrain without elevation


@pytest.fixture()
def site(tmp_path: Path) -> dict[str, Path]:
    """A survey directory and a site whose register and rasterize outputs are current.

    Registration is not what is tested here; its outputs are written with the record
    `sitemap register` writes, so `run` starts at layers.
    """
    survey = tmp_path / "survey"
    (survey / "scans").mkdir(parents=True)
    (survey / "gps.csv").write_text("t,lat,lon,h\n")
    (survey / "scans" / "000000.laz").write_bytes(b"not read here")
    sd = SiteDir.open(tmp_path / "site")
    sd.map_laz.write_bytes(b"map")
    sd.trajectory_csv.write_text("t\n")
    write_report(sd.register_report, {"provenance": record("register", {"survey": survey}, None, default_settings("register", None))})
    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (E0, N0, E0 + 90.0, N0 + 40.0), 0.2)
    elev = np.full(g.shape, 540.0, np.float32)
    col_x = E0 + (np.arange(g.shape[1]) + 0.5) * g.resolution
    elev[:, col_x > E0 + 60.0] = np.nan  # x > 60 m: a scan gap, no ground
    g["elevation"] = elev
    g["ground"] = elev.copy()
    g["traversable"] = np.where(np.isnan(elev), 0.0, 1.0).astype(np.float32)
    rec = record("rasterize", {"map": sd.map_laz}, None, default_settings("rasterize", None))
    g.tags[TIFF_TAG] = json.dumps(rec)
    g.write(sd.terrain_tif)
    sd.terrain_png.write_bytes(b"png")
    write_report(sd.rasterize_report, {"provenance": rec})
    designs = {}
    for key, dig in (("a", DIG_A), ("b", DIG_B), ("nogr", DIG_NO_GROUND)):
        designs[key] = tmp_path / f"design_{key}.kml"
        designs[key].write_text(_kml([("dig depth=1.0", dig), DUMP]))
    return {"survey": survey, "site": sd.root, **designs}


def _run(survey: Path, design: Path, site: Path, *extra: str):
    # Up to plan: what is tested is the record of layers and plan; excavate keeps the same
    # kind of record and would only add its simulation time.
    return CliRunner().invoke(app, ["run", str(survey), str(design), "--site", str(site), "--until", "plan", *extra])


def _ran(output: str) -> list[str]:
    return [s for s in ("register", "rasterize", "layers", "plan") if f"▶ {s}" in output]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_digest_is_content_not_mtime(tmp_path: Path) -> None:
    f = tmp_path / "a.bin"
    f.write_bytes(b"x" * 3_000_000)  # longer than one streamed read
    assert digest(f)["sha256"] == hashlib.sha256(b"x" * 3_000_000).hexdigest() and digest(f)["size"] == 3_000_000
    d = tmp_path / "survey"
    (d / "scans").mkdir(parents=True)
    (d / "gps.csv").write_text("1\n")
    (d / "scans" / "0.pcd").write_text("a")
    h0 = digest(d)["sha256"]
    os.utime(d / "scans" / "0.pcd", (1, 1))
    (d / "truth").mkdir()
    (d / "truth" / "world.json").write_text("{}")  # not read by registration
    assert digest(d)["sha256"] == h0
    (d / "scans" / "0.pcd").write_text("b")
    assert digest(d)["sha256"] != h0


def test_design_swap_redoes_layers_and_plan(site: dict[str, Path]) -> None:
    r = _run(site["survey"], site["a"], site["site"])
    assert r.exit_code == 0, r.output
    assert _ran(r.output) == ["layers", "plan"]
    sd = SiteDir(site["site"])
    plan = json.loads(sd.plan_json.read_text())
    assert plan["provenance"]["inputs"]["site"]["sha256"] == _sha(sd.site_tif)
    layers = json.loads(sd.layers_report.read_text())
    assert layers["provenance"]["inputs"]["design"]["sha256"] == _sha(site["a"])
    assert layers["provenance"]["inputs"]["terrain"]["sha256"] == _sha(sd.terrain_tif)

    # Nothing changed, or only mtimes: nothing runs.
    os.utime(site["a"], None)
    r = _run(site["survey"], site["a"], site["site"])
    assert r.exit_code == 0 and _ran(r.output) == [], r.output

    # Another design whose file is older than every output (mtime rules would keep the old plan).
    os.utime(site["b"], (1_000_000, 1_000_000))
    r = _run(site["survey"], site["b"], site["site"])
    assert r.exit_code == 0, r.output
    assert _ran(r.output) == ["layers", "plan"]
    layers = json.loads(sd.layers_report.read_text())
    assert layers["totals"]["dig_area_m2"] == pytest.approx(Polygon(DIG_B).area, rel=0.01)
    plan = json.loads(sd.plan_json.read_text())
    assert plan["provenance"]["inputs"]["site"]["sha256"] == _sha(sd.site_tif)
    assert plan["metrics"]["dig_area_m2"] == pytest.approx(Polygon(DIG_B).area, rel=0.02)

    # A changed survey makes the map stale, and so everything after it.
    from pipelines.provenance import stale_reasons

    (site["survey"] / "gps.csv").write_text("t,lat,lon,h\n0,0,0,0\n")
    assert stale_reasons(sd, "register", site["survey"], site["b"], None)
    assert not stale_reasons(sd, "plan", site["survey"], site["b"], None)


def test_failed_plan_leaves_no_stale_plan(site: dict[str, Path]) -> None:
    sd = SiteDir(site["site"])
    r = _run(site["survey"], site["a"], site["site"])
    assert r.exit_code == 0 and sd.plan_json.exists(), r.output
    # The new dig area lies where the terrain has no ground: layers succeeds, plan cannot.
    r = _run(site["survey"], site["nogr"], site["site"])
    assert r.exit_code == 2, r.output
    assert _ran(r.output) == ["layers", "plan"]
    assert "sitemap plan: error:" in r.output
    layers = json.loads(sd.layers_report.read_text())
    assert layers["provenance"]["inputs"]["design"]["sha256"] == _sha(site["nogr"])
    assert not any(p.exists() for p in (sd.plan_json, sd.plan_geojson, sd.plan_kml, sd.plan_png))
    # The same holds for `sitemap plan` alone after the site changed under an old plan.
    assert _run(site["survey"], site["a"], site["site"]).exit_code == 0 and sd.plan_json.exists()
    r = CliRunner().invoke(app, ["layers", str(site["nogr"]), "--site", str(sd.root), "--quiet"])
    assert r.exit_code == 0, r.output
    assert sd.plan_json.exists()  # layers alone leaves the old plan ...
    r = CliRunner().invoke(app, ["plan", "--site", str(sd.root), "--quiet"])
    assert r.exit_code == 2
    assert not sd.plan_json.exists()  # ... until plan fails on the new site.tif


def test_plan_failing_for_an_option_keeps_a_current_plan(site: dict[str, Path]) -> None:
    sd = SiteDir(site["site"])
    assert _run(site["survey"], site["a"], site["site"]).exit_code == 0
    r = CliRunner().invoke(app, ["plan", "--site", str(sd.root), "--preset", "nonsense"])
    assert r.exit_code == 2
    assert sd.plan_json.exists()  # made from the site.tif that is there: still its plan


def test_failed_layers_removes_site_and_plan_of_the_old_design(site: dict[str, Path], tmp_path: Path) -> None:
    sd = SiteDir(site["site"])
    assert _run(site["survey"], site["a"], site["site"]).exit_code == 0
    bad = tmp_path / "broken.kml"
    bad.write_text("<kml><Document><Placemark>")
    r = _run(site["survey"], bad, site["site"])
    assert r.exit_code == 2 and "broken.kml" in r.output
    assert not sd.site_tif.exists() and not sd.plan_json.exists()
    assert sd.terrain_tif.exists()  # made from the same map: still current
