"""`make -k -j2 plans` over a sites/ directory: two sites of a small simulated survey
with different designs, and one broken site.

The truth: the broken site's own one-line error and no output of it; both good sites
planned with their own design (the cut area of each layers report is the square the
test drew, computed here); a second `make` runs no stage; a changed design re-runs
layers and plan of that site only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pyproj import Transformer

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
T = Transformer.from_crs(32632, 4326, always_xy=True)
# Ground the simulated route below scans densely (UTM 32N): the dig squares go there.
CX, CY = 462823.9, 5250606.1
SYNTH = """synth:
  duration_s: 40
  columns: 256
  max_range_m: 30
  vehicle:
    waypoints: [[-22.0, 5.0], [-10.0, 3.5], [-2.0, -4.0], [2.0, -12.0], [8.0, -17.0], [15.0, -17.0], [22.0, -12.0], [30.0, -6.0]]
"""
CONFIG = "rasterize:\n  resolution: 0.2\n"


def design_kml(side: float, dx: float = 0.0) -> str:
    marks = []
    x0, y0 = CX + dx - side / 2, CY - side / 2
    for name, (a, b, c, d) in (("dig depth=0.5", (x0, y0, x0 + side, y0 + side)), ("dump", (x0, y0 + side + 3, x0 + side, y0 + 2 * side + 3))):
        ring = [(a, b), (c, b), (c, d), (a, d), (a, b)]
        coords = " ".join("{:.9f},{:.9f},0".format(*T.transform(x, y)) for x, y in ring)
        marks.append(
            f"<Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        )
    return '<?xml version="1.0" encoding="UTF-8"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document>' + "".join(marks) + "</Document></kml>\n"


def _make(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    sitemap = f"{sys.executable} -m pipelines.cli"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    cmd = ["make", "-C", str(REPO), f"SITES_DIR={tmp / 'sites'}", f"OUT={tmp / 'out'}", f"SITEMAP={sitemap}", "SETUP=", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)


@pytest.fixture(scope="module")
def sites(tmp_path_factory) -> Path:
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    tmp = tmp_path_factory.mktemp("make")
    (tmp / "synth.yaml").write_text(SYNTH)
    # One simulated survey (seed 2: its route scans the dig squares densely), linked into
    # both sites, as the convention allows; each site is registered and planned on its own.
    r = subprocess.run(
        [sys.executable, "-m", "pipelines.cli", "synth", str(tmp / "survey"), "--config", str(tmp / "synth.yaml"), "--seed", "2", "--quiet"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    for name, side in (("alpha", 4.0), ("beta", 3.0)):
        d = tmp / "sites" / name
        d.mkdir(parents=True)
        (d / "survey").symlink_to(tmp / "survey")
        (d / "design.kml").write_text(design_kml(side))
        (d / "config.yaml").write_text(CONFIG)
    broken = tmp / "sites" / "broken"
    (broken / "survey").mkdir(parents=True)
    (broken / "survey" / "gps.csv").write_text("this is not a GPS log\n")
    (broken / "design.kml").write_text(design_kml(4.0))
    return tmp


def test_make_plans_every_site_and_only_stale_stages(sites: Path) -> None:
    tmp = sites
    out = tmp / "out"
    r = _make(tmp, "-k", "-j2", "plans")
    assert r.returncode != 0  # the broken site fails ...
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("sitemap ")]
    assert len(err) == 1 and "error:" in err[0] and str(tmp / "sites" / "broken" / "survey") in err[0], r.stderr
    assert not (out / "broken" / "map.laz").exists() and not (out / "broken" / "plan").exists()
    for name, side in (("alpha", 4.0), ("beta", 3.0)):  # ... and the others are planned with their own design
        report = json.loads((out / name / "layers_report.json").read_text())
        assert report["totals"]["dig_area_m2"] == pytest.approx(side * side, rel=0.06)
        plan = json.loads((out / name / "plan" / "plan.json").read_text())
        assert plan["base_poses"] and plan["provenance"]["inputs"]["site"]["path"].endswith(f"{name}/site.tif")

    r = _make(tmp, "-j2", "plans", "SITES=alpha beta")
    assert r.returncode == 0, r.stderr
    assert "pipelines.cli register" not in r.stdout and "pipelines.cli plan " not in r.stdout  # nothing stale

    alpha_plan = (out / "alpha" / "plan" / "plan.json").stat().st_mtime_ns
    (tmp / "sites" / "beta" / "design.kml").write_text(design_kml(3.5, dx=0.5))  # an edited design
    os.utime(tmp / "sites" / "beta" / "design.kml", (1_000_000, 1_000_000))  # older than every output: mtimes alone would miss it
    r = _make(tmp, "-j2", "plans", "SITES=alpha beta")
    assert r.returncode == 0, r.stderr
    ran = [ln.split("pipelines.cli ")[1].split()[0] for ln in r.stdout.splitlines() if "pipelines.cli " in ln]
    assert sorted(ran) == ["layers", "plan"], r.stdout
    assert json.loads((out / "beta" / "layers_report.json").read_text())["totals"]["dig_area_m2"] == pytest.approx(3.5 * 3.5, rel=0.06)
    assert (out / "alpha" / "plan" / "plan.json").stat().st_mtime_ns == alpha_plan
