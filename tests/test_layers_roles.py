"""Roles from free-text names (docs/layers.md, Roles): a name that is or starts with a
role beats its folder; a role word inside free text does not override a folder's role;
disagreements are warnings naming both; the summary line counts the roles."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import CRS, Transformer
from shapely.geometry import Polygon
from typer.testing import CliRunner

from pipelines.cli import app
from sitemap.grid import SiteGrid
from sitemap.layers.roles import Role, role_in_name

DATA = Path(__file__).parent / "data" / "kml"
E0, N0 = 466000.0, 5251000.0
CODE = {"dig": 1, "dump": 2, "neutral": 3, "nogo": 4, "obstacle": 4, "nodump": 6}  # CONTRACTS.md §4


@pytest.mark.parametrize(
    ("name", "role", "leading"),
    [
        ("dig", Role.DIG, True),
        ("dig depth=1", Role.DIG, True),
        ("Dig depth = 1.2 m", Role.DIG, True),
        ("no-go: gas main", Role.NOGO, True),
        ("1. Aushub", Role.DIG, True),
        ("Weg entlang Zaun", Role.OBSTACLE, False),
        ("Zufahrt no dump", Role.NODUMP, False),
    ],
)
def test_role_in_name_tells_a_leading_role_from_a_word_in_free_text(name, role, leading):
    found = role_in_name(name)
    assert found is not None and found.role is role and found.leading is leading


def test_role_in_name_of_plain_text_is_none():
    assert role_in_name("Graben Leitung") is None and role_in_name("digital") is None and role_in_name("") is None


@pytest.fixture()
def site(tmp_path) -> Path:
    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (E0, N0, E0 + 60.0, N0 + 40.0), 0.1)
    g["elevation"] = np.full(g.shape, 540.0, np.float32)
    g["traversable"] = np.ones(g.shape, np.float32)
    d = tmp_path / "site"
    g.write(d / "terrain.tif")
    return d


def test_folder_role_survives_a_role_word_in_free_text_and_a_leading_name_role_beats_the_folder(site):
    r = CliRunner().invoke(app, ["layers", str(DATA / "free_text_roles.kml"), "--site", str(site)])
    assert r.exit_code == 0, r.output
    truth = json.loads((DATA / "free_text_roles.truth.json").read_text())
    report = json.loads((site / "layers_report.json").read_text())
    roles = {f["name"]: f["role"] for f in report["features"]}  # names are labels: "placemark 1 'Weg entlang Zaun' (folder 'nodump')"
    assert len(roles) == len(truth)
    for t in truth:
        (label,) = [k for k in roles if f"'{t['name']}'" in k]
        assert roles[label] == t["role"], label
    # The summary line counts the roles assigned (the example, in its order).
    assert report["roles"] == {"dig": 1, "dump": 2, "nogo": 1, "nodump": 1, "obstacle": 1}
    assert "1 dig, 2 dump, 1 nogo, 1 nodump, 1 obstacle" in " ".join(r.stderr.split())
    # Each disagreement is one warning naming both roles and the folder.
    weg = [w for w in report["warnings"] if "'Weg entlang Zaun'" in w]
    gas = [w for w in report["warnings"] if "'no-go: gas main'" in w]
    assert len(weg) == 1 and "obstacle" in weg[0] and "nodump" in weg[0] and "'nodump'" in weg[0]
    assert len(gas) == 1 and "nogo" in gas[0] and "'dump'" in gas[0]
    assert not [w for w in report["warnings"] if any(f"'{n}'" in w for n in ("dig depth=1", "Deponie Nord", "Haufen", "Kran"))]
    # The mask: cell centres inside each drawn rectangle (lon/lat -> UTM independently) carry its role's code.
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    with rasterio.open(site / "site.tif") as src:
        mask = src.read(list(src.descriptions).index("excavation_mask") + 1)
        g = SiteGrid(CRS.from_epsg(32632), src.transform, src.shape)
    X, Y = g.cell_centers()
    for t in truth:
        x, y = to_utm.transform(*np.array(t["exterior"]).T)
        xmin, xmax, ymin, ymax = x.min(), x.max(), y.min(), y.max()
        inside = (X > xmin + 0.05) & (X < xmax - 0.05) & (Y > ymin + 0.05) & (Y < ymax - 0.05)
        assert inside.sum() > 0.9 * Polygon(np.column_stack([x, y])).area / 0.01
        assert np.all(mask[inside] == CODE[t["role"]]), t["name"]
