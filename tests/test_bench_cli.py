"""`sitemap bench` end to end: the contract's JSON keys, the CSV with its attribution, dask workers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer
from shapely.geometry import Polygon, box, mapping
from typer.testing import CliRunner

from pipelines.cli import app

ATTR = "Building footprints (c) OpenStreetMap contributors, ODbL 1.0"
E0, N0 = 465000.0, 5247000.0  # central Zürich, UTM 32N
_to_ll = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)


def square(x: float, y: float, side: float) -> Polygon:
    return box(E0 + x, N0 + y, E0 + x + side, N0 + y + side)


def write_fc(path: Path, polys: list[Polygon], **members) -> Path:
    feats = []
    for p in polys:
        ll = Polygon(np.array(_to_ll.transform(*np.asarray(p.exterior.coords).T)).T)
        feats.append({"type": "Feature", "properties": {}, "geometry": mapping(ll)})
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats, **members}))
    return path


def three_footprints(tmp_path: Path) -> Path:
    ell = Polygon([(0, 0), (30, 0), (30, 12), (14, 12), (14, 28), (0, 28)])
    from shapely import affinity

    return write_fc(
        tmp_path / "three.geojson",
        [square(0, 0, 24), square(200, 0, 32), affinity.translate(ell, E0 + 400, N0)],
        attribution=ATTR,
    )


def _bench(args: list[str]):
    return CliRunner().invoke(app, ["bench", *args])


def _check_contract(doc: dict, dataset: str, n: int) -> None:
    assert doc["dataset"] == dataset and doc["sites"] == n
    assert 0.0 <= doc["success_rate"] <= 1.0
    for k in ("S_p", "S_w", "S_w_digbench", "coverage", "coverage_strict"):
        assert set(doc[k]) == {"mean", "std"}
    assert {"median", "max"} <= set(doc["plan_time_s"])
    assert len(doc["per_site"]) == n and all({"id", "success"} <= set(r) for r in doc["per_site"])
    assert "OpenStreetMap" in doc["attribution"] and "ODbL 1.0" in doc["attribution"]


def test_bench_full_planner_on_three_foundations(tmp_path: Path):
    fp = three_footprints(tmp_path)
    out, csv = tmp_path / "r.json", tmp_path / "r.csv"
    res = _bench([str(fp), "--dataset", "foundations", "--workers", "1", "--out", str(out), "--csv", str(csv), "--quiet"])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    _check_contract(doc, "foundations", 3)
    assert doc["planner"] == "full" and doc["orientation_optimization"] is True
    assert doc["success_rate"] == 1.0 and doc["coverage"]["mean"] >= 0.99
    # The three dig areas are the footprints: 24², 32² and the L.
    areas = sorted(r["dig_area_m2"] for r in doc["per_site"])
    assert areas == pytest.approx(sorted([576.0, 1024.0, 30 * 12 + 14 * 16]), rel=1e-6)
    # Beside it, in the same run: the full planner with θ = φ and the zig-zag baseline.
    assert [(c["planner"], c["orientation_optimization"]) for c in doc["compared_with"]] == [("full", False), ("zigzag", False)]
    for c in doc["compared_with"]:
        _check_contract(c, "foundations", 3)
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("# Building footprints © OpenStreetMap contributors, ODbL 1.0")
    assert lines[1].startswith("dataset,planner,orientation_optimization,id,success") and len(lines) == 2 + 3 * 3


def test_bench_zigzag_exterior_with_dask_workers(tmp_path: Path):
    fp = three_footprints(tmp_path)
    out = tmp_path / "z.json"
    res = _bench([str(fp), "--dataset", "exterior", "--planner", "zigzag", "--workers", "2", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    _check_contract(doc, "exterior", 3)
    assert doc["planner"] == "zigzag" and doc["orientation_optimization"] is False and "compared_with" not in doc
    # Exterior ring of 3 m around each building: (w+6)(h+6) - wh.
    assert sorted(r["dig_area_m2"] for r in doc["per_site"]) == pytest.approx(sorted([30**2 - 24**2, 38**2 - 32**2, 36 * 34 - 584]), rel=1e-6)
    assert [r["id"] for r in doc["per_site"]] == ["0", "1", "2"]  # file order kept across workers


def test_bench_user_errors_are_one_line(tmp_path: Path):
    fp = three_footprints(tmp_path)
    res = _bench([str(fp), "--dataset", "crops"])
    assert res.exit_code != 0 and "--crops" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    res = _bench([str(fp), "--dataset", "pits"])
    assert res.exit_code != 0 and "--dataset must be one of" in res.stderr
    res = _bench([str(tmp_path / "missing.geojson"), "--dataset", "foundations"])
    assert res.exit_code != 0 and "file not found" in res.stderr


def test_bench_planner_script_writes_results_and_section(tmp_path: Path):
    from bench.bench_planner import main

    out, md = tmp_path / "planner.json", tmp_path / "planner.md"
    assert main(["--limit", "2", "--datasets", "foundations", "--workers", "1", "--out", str(out), "--md", str(md)]) == 0
    doc = json.loads(out.read_text())
    assert [(r["planner"], r["orientation_optimization"]) for r in doc["runs"]] == [("full", True), ("full", False), ("zigzag", False)]
    assert all(r["sites"] == 2 for r in doc["runs"]) and set(doc["ratios"]["foundations"]) >= {"S_p", "S_w", "coverage"}
    text = md.read_text()
    assert "| Foundations | full | 2 |" in text and "19.89" in text and "© OpenStreetMap contributors, ODbL 1.0" in text


def test_planner_bench_journal_resumes_and_survives_a_cut_line(tmp_path):
    """A long run appends each finished site; a rerun skips them, and a last line cut
    off by a kill is ignored."""
    from bench.bench_planner import _journal_writer, _read_journal

    path = tmp_path / "run.journal.jsonl"
    write = _journal_writer(path, "crops", "full")
    write({"id": "63", "success": True, "plan_time_s": 1.5, "S_p": float("nan")})
    write({"id": "42", "success": False, "plan_time_s": 2.0})
    with path.open("a") as f:
        f.write('{"dataset": "crops", "run": "full", "row": {"id": "9')  # killed mid-line
    done = _read_journal(path)
    assert set(done) == {("crops", "full")}
    assert set(done[("crops", "full")]) == {"63", "42"}
    write({"id": "58", "success": False, "error": "worker error: KilledWorker: ...", "plan_time_s": None})
    assert "58" not in _read_journal(path)[("crops", "full")]  # a dead worker is retried, not a result
    write({"id": "95", "success": True, "plan_time_s": 3.0})  # the resumed run goes on
    assert set(_read_journal(path)[("crops", "full")]) == {"63", "42", "95"}
    assert done[("crops", "full")]["63"]["S_p"] is None  # NaN is not JSON
    assert _read_journal(tmp_path / "missing.jsonl") == {}


def test_an_interrupted_full_run_is_assembled_from_its_journal_and_can_resume(tmp_path):
    """``--assemble`` plans nothing: the results hold exactly the journal's sites, say
    which of how many, and the journal stays for the resumed run."""
    from bench.bench_planner import _journal_writer, _sites
    from bench.bench_planner import main as bench_main

    ids = [s.id for s in _sites("foundations", None, None, True)[0]]
    path = tmp_path / "run.journal.jsonl"
    write = _journal_writer(path, "foundations", "full")
    legs = [{"from": 0, "to": 1, "solved": True, "method": "direct", "time_s": 0.1, "cpu_s": 0.01, "length_m": 2.0, "reeds_shepp_m": 2.0}]
    nav = {"legs": 1, "solved": 1, "invalid_states": 0, "checked_states": 9, "per_leg": legs}
    for i in (4, 0):  # finished out of order (two workers)
        write({"id": ids[i], "success": True, "plan_time_s": 1.0, "coverage": 1.0, "navigation": nav})
    out = tmp_path / "planner_nav.json"
    args = ["--assemble", "--full", "--paths", "--paths-only", "--datasets", "foundations", "--journal", str(path), "--out", str(out)]
    assert bench_main([*args, "--md", str(tmp_path / "nav.md")]) == 0
    doc = json.loads(out.read_text())
    run = doc["runs"][0]
    assert doc["partial"] is True and run["sites"] == 2 and run["sites_total"] == len(ids)
    assert run["site_ids"] == [ids[0], ids[4]]  # in file order
    assert run["navigation"]["legs"] == 2 and run["navigation"]["leg_success_rate"] == 1.0
    assert path.exists()


def test_planner_ratios_are_paired_over_the_sites_both_planned():
    """A baseline that succeeds only on a small site is compared with the full planner
    on every site both scored, not on its successes alone."""
    from bench.bench_planner import paired_ratios

    def run(planner, rows):
        return {
            "dataset": "crops",
            "planner": planner,
            "orientation_optimization": planner == "full",
            "plan_time_s": {"median": 2.0 if planner == "full" else 0.5},
            "per_site": rows,
        }

    full = [
        {"id": "small", "S_p": 10.0, "S_w": 4.0, "coverage": 1.0, "coverage_strict": 1.0},
        {"id": "large", "S_p": 90.0, "S_w": 4.0, "coverage": 1.0, "coverage_strict": 1.0},
        {"id": "crashed", "S_p": None, "error": "planner error"},
    ]
    zz = [
        {"id": "small", "S_p": 10.0, "S_w": 5.0, "coverage": 0.9, "coverage_strict": 0.8, "success": True},
        {"id": "large", "S_p": 60.0, "S_w": 5.0, "coverage": 0.9, "coverage_strict": 0.8, "success": False, "error": "on dug ground"},
        {"id": "crashed", "S_p": 5.0, "S_w": 5.0, "coverage": 0.9, "coverage_strict": 0.8},
    ]
    r = paired_ratios([run("full", full), run("zigzag", zz)])["crops"]
    assert r["paired_sites"] == 2
    assert r["S_p"] == pytest.approx(100.0 / 70.0) and r["S_w"] == pytest.approx(0.8)
    assert r["coverage"] == pytest.approx(1 / 0.9) and r["plan_time_s"] == pytest.approx(4.0)


def test_full_planner_bench_can_stop_at_the_smallest_crop_windows():
    """``--full --crop-limit K``: the K smallest windows, smallest first (a journalled
    run of the large Exterior Crops windows resumes from there)."""
    from bench.bench_planner import DATA, _n_windows, _sites
    from planning.bench.datasets import read_footprints

    win = read_footprints(DATA / "zurich_crops_dev.geojson")
    smallest = [i for _, i in sorted((p.area, i) for p, i in zip(win.polygons, win.ids))][:3]
    sites, _ = _sites("crops", None, 3, True)
    assert [s.id for s in sites] == smallest and _n_windows() == 60


def test_planning_time_scaling_fit_recovers_a_power_law():
    from bench.bench_planner import time_scaling

    rows = [{"dig_area_m2": a, "plan_time_s": 2.0 * a**1.5} for a in np.geomspace(1e3, 1e6, 12)]
    b, c = time_scaling(rows)
    assert b == pytest.approx(1.5) and c == pytest.approx(2.0)
    assert time_scaling(rows[:5]) is None  # too few sites to fit


def test_coverage_ceilings_are_added_for_the_low_coverage_sites_only():
    from pyproj import CRS
    from shapely.geometry import box

    from bench.bench_planner import add_ceilings
    from planning.bench.datasets import BenchSite
    from sitemap.machine import MachineProfile

    extent = box(-30, -20, 60, 20)
    strip = box(0, -1, 40, 1)  # 2 m wide: only its mouth is within R_max of a free stand
    sites = [
        BenchSite("narrow", "exterior", CRS.from_epsg(32632), strip, extent.difference(strip.union(box(-30, -20, 0, 20))), extent),
        BenchSite("open", "exterior", CRS.from_epsg(32632), box(0, 0, 20, 20)),
    ]
    rows = [{"id": "narrow", "coverage": 0.1, "success": True}, {"id": "open", "coverage": 1.0, "success": True}]
    run = {"dataset": "exterior", "planner": "full", "orientation_optimization": True, "per_site": rows}
    asked = []
    add_ceilings([run], lambda ds: asked.append(ds) or sites, MachineProfile())
    assert set(run["coverage_ceiling"]) == {"narrow"} and 0.1 < run["coverage_ceiling"]["narrow"] < 0.2
    add_ceilings([run], lambda ds: pytest.fail("recomputed"), MachineProfile())  # kept, not recomputed
    assert asked == ["exterior"]
