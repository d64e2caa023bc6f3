"""`sitemap plan-batch` in one process and its site list; `sitemap stamp` for Make.

The truth: the lists' own contents (names, which entry is wrong), the broken design's
one-line error, hashlib over the inputs for the stamp, and the site.tif given (its
sha256 in the returned plan's provenance).
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipelines.batch_job import make_job, plan_site_job
from pipelines.batch_sites import SiteEntry, read_sites
from pipelines.cli import app
from sitemap.errors import SitemapError

KML = Path(__file__).parent / "data" / "kml" / "ge_pro_testsite.kml"


@pytest.fixture(scope="module")
def site_dir(tmp_path_factory) -> Path:
    """A flat 60 x 40 m terrain with the test design merged (the batch benchmark's site)."""
    from bench.scaling import make_site

    return make_site(tmp_path_factory.mktemp("batch"))


def test_site_lists(tmp_path: Path, site_dir: Path) -> None:
    (tmp_path / "d.kml").write_text("<kml/>")
    y = tmp_path / "sites.yaml"
    y.write_text(f"sites:\n  - {{name: a, site: {site_dir}}}\n  - {{site: {site_dir}, design: d.kml}}\n")
    a, b = read_sites(y)
    assert (a.name, a.mode) == ("a", "plan") and (b.name, b.mode) == ("site", "layers")
    assert b.design == tmp_path / "d.kml"  # relative to the list
    c = tmp_path / "sites.csv"
    with c.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["name", "survey", "design", "site", "config"])
        w.writerow(["x", "", "", str(site_dir), ""])
    assert [e.name for e in read_sites(c)] == ["x"]
    for text, msg in (
        (f"- {{name: a, site: {site_dir}}}\n- {{name: a, site: {site_dir}}}\n", "name 'a' given twice"),
        ("- {name: a, survey: nowhere, design: d.kml}\n", "survey"),
        ("- {name: 'a b', site: x}\n", "name 'a b'"),
        (f"- {{name: a, site: {site_dir}, colour: red}}\n", "unknown key"),
        ("- {name: a, design: d.kml}\n", "give survey and design, or site"),
    ):
        y.write_text(text)
        with pytest.raises(SitemapError, match=msg) as ei:
            read_sites(y)
        assert str(y) in str(ei.value)


@pytest.mark.slow  # a `sitemap plan` child process
def test_by_value_job_returns_the_site(tmp_path: Path, site_dir: Path) -> None:
    job = make_job(SiteEntry("v", site=site_dir), tmp_path / "out", by_value=True)
    assert job.out is None and set(job.files) >= {"site/site.tif"}
    r = plan_site_job(job)
    assert r["success"], r
    plan = json.loads(r["files"]["plan/plan.json"])
    assert plan["provenance"]["inputs"]["site"]["sha256"] == hashlib.sha256((site_dir / "site.tif").read_bytes()).hexdigest()
    assert r["poses"] == len(plan["base_poses"]) and r["coverage"] >= 0.99


@pytest.mark.slow  # `sitemap layers` and `plan` child processes
def test_batch_in_one_process_reports_each_site(tmp_path: Path, site_dir: Path) -> None:
    bad = tmp_path / "broken.kml"
    bad.write_text("<kml><Document><Placemark>")
    y = tmp_path / "sites.yaml"
    y.write_text(f"sites:\n  - {{name: good, site: {site_dir}}}\n  - {{name: bad, site: {site_dir}, design: broken.kml}}\n")
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["plan-batch", str(y), "--out", str(out), "--workers", "1"])
    assert r.exit_code == 1, r.output
    rows = {row["site"]: row for row in csv.DictReader((out / "summary.csv").open())}
    assert sorted(rows) == ["bad", "good"]
    assert rows["good"]["success"] == "True" and int(rows["good"]["poses"]) > 0
    assert rows["bad"]["success"] == "False" and rows["bad"]["error"].startswith("sitemap layers: error:") and "broken.kml" in rows["bad"]["error"]
    assert (out / "good" / "plan" / "plan.json").exists() and not (out / "bad" / "plan").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["succeeded"] == 1 and summary["failed"] == 1


def test_bad_list_is_one_line(tmp_path: Path) -> None:
    y = tmp_path / "sites.txt"
    y.write_text("x")
    r = CliRunner().invoke(app, ["plan-batch", str(y), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "sites.txt" in r.output and ".yaml, .yml or .csv" in r.output


def test_stamp_changes_only_with_content(tmp_path: Path) -> None:
    f = tmp_path / "design.kml"
    f.write_text("one")
    s = tmp_path / "o" / ".design.sha256"
    assert CliRunner().invoke(app, ["stamp", str(s), str(f)]).exit_code == 0
    assert s.read_text().split()[0] == hashlib.sha256(b"one").hexdigest()
    os.utime(s, (1000, 1000))
    os.utime(f, None)
    assert CliRunner().invoke(app, ["stamp", str(s), str(f)]).exit_code == 0
    assert s.stat().st_mtime == 1000  # touched input: stamp untouched
    f.write_text("two")
    assert CliRunner().invoke(app, ["stamp", str(s), str(f)]).exit_code == 0
    assert s.stat().st_mtime > 1000 and s.read_text().split()[0] == hashlib.sha256(b"two").hexdigest()
    r = CliRunner().invoke(app, ["stamp", str(s), str(tmp_path / "missing")])
    assert r.exit_code == 2 and "missing" in r.output


def test_site_lost_with_its_workers_keeps_no_plan_of_other_inputs(tmp_path: Path) -> None:
    from pipelines.batch_job import prune_failed
    from sitemap.provenance import record

    src = tmp_path / "listed"
    src.mkdir()
    (src / "site.tif").write_bytes(b"the new site")
    dest = tmp_path / "out" / "x"
    (dest / "plan").mkdir(parents=True)
    (dest / "site.tif").write_bytes(b"an older site")  # from an earlier batch
    (dest / "plan" / "plan.json").write_text(json.dumps({"provenance": record("plan", {"site": dest / "site.tif"}, None, {})}))
    keep = tmp_path / "out" / "y"
    (keep / "plan").mkdir(parents=True)
    (keep / "site.tif").write_bytes(b"the new site")
    (keep / "plan" / "plan.json").write_text(json.dumps({"provenance": record("plan", {"site": keep / "site.tif"}, None, {})}))
    prune_failed(SiteEntry("x", site=src), dest)
    prune_failed(SiteEntry("y", site=src), keep)
    assert not (dest / "site.tif").exists() and not (dest / "plan" / "plan.json").exists()
    assert (keep / "plan" / "plan.json").exists()  # made from the very site.tif listed: still its plan
