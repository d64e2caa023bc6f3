"""`sitemap register` through the CLI: outputs, settings precedence, and bad input
(exit status != 0, one line naming the file and the problem, no map.laz)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipelines.cli import app


@pytest.fixture(scope="module")
def tiny_survey(tmp_path_factory) -> Path:
    """11 sweeps, 5 s, a sparse 64-beam LiDAR: enough for every code path, quick to register."""
    from sitemap.synth import SynthConfig, make_survey

    d = tmp_path_factory.mktemp("tiny") / "survey"
    make_survey(d, SynthConfig(duration_s=5.0, sweep_period_s=0.5, beams=64, columns=512, design_kml=False))
    return d


def run(args: list[str]):
    return CliRunner().invoke(app, ["register", *args], catch_exceptions=False)


def copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "survey"
    shutil.copytree(src, dst)
    return dst


def assert_user_error(result, site: Path, *names: str) -> str:
    assert result.exit_code != 0
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("sitemap register: error:")
    for n in names:
        assert n in err, err
    assert not (site / "map.laz").exists()
    assert not list(site.glob(".map.laz*")) if site.exists() else True
    return err


def test_help_has_an_example():
    r = CliRunner().invoke(app, ["register", "--help"])
    assert r.exit_code == 0 and "Example: sitemap register" in r.output


def test_register_writes_outputs_with_settings_precedence(tiny_survey, tmp_path):
    """One corrupt and one empty scan are skipped and counted; YAML < CLI for settings."""
    d = copy(tiny_survey, tmp_path)
    scans = sorted((d / "scans").iterdir())
    scans[3].write_bytes(b"\x00garbage, not a point cloud")
    scans[7].write_bytes(b"")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("register:\n  mapping:\n    voxel_m: 0.2\n  loops:\n    enabled: false\nsurvey:\n  max_range_m: 50.0\n")
    site = tmp_path / "site"
    r = run([str(d), "--site", str(site), "--config", str(cfg), "--voxel", "0.1", "--quiet"])
    assert r.exit_code == 0, r.stderr
    rep = json.loads((site / "register_report.json").read_text())
    assert rep["sweeps"]["total"] == 11 and rep["sweeps"]["used"] == 9 and rep["sweeps"]["dropped"] == 2
    assert {Path(x["source"]).name for x in rep["sweeps"]["dropped_detail"]} == {scans[3].name, scans[7].name}
    assert rep["config"]["register"]["mapping"]["voxel_m"] == 0.1  # CLI over YAML
    assert rep["config"]["register"]["loops"]["enabled"] is False  # YAML over defaults
    assert rep["config"]["survey"]["max_range_m"] == 50.0
    assert rep["config"]["survey"]["lever_arm"] == [-0.4, 0.25, 0.6]  # from survey.yaml
    assert set(rep["timings_s"]) >= {"odometry", "graph", "loops", "mapping", "write"}
    rows = (site / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "time,x,y,z,qx,qy,qz,qw" and len(rows) == 1 + 9
    from sitemap.io.map_laz import read_map_laz

    m = read_map_laz(site / "map.laz")
    assert m.crs.to_epsg() == 4978 and len(m.xyz) == rep["map"]["points"] > 1000
    # no stray temporaries in the site directory
    assert sorted(p.name for p in site.iterdir()) == ["map.laz", "register_report.json", "trajectory.csv"]


@pytest.mark.parametrize("bad", [slice(1, 5), slice(-3, None)], ids=["early", "at-the-end"])
def test_many_corrupt_scans_fail(tiny_survey, tmp_path, bad):
    d = copy(tiny_survey, tmp_path)
    for p in sorted((d / "scans").iterdir())[bad]:  # 4 or 3 of 11: more than 20 %
        p.write_bytes(b"broken")
    site = tmp_path / "site"
    err = assert_user_error(run([str(d), "--site", str(site)]), site, str(d), "corrupt or empty")
    assert "of 11 sweeps" in err


def test_missing_gps(tiny_survey, tmp_path):
    d = copy(tiny_survey, tmp_path)
    (d / "gps.csv").unlink()
    site = tmp_path / "site"
    assert_user_error(run([str(d), "--site", str(site)]), site, "gps.csv")


def test_empty_gps(tiny_survey, tmp_path):
    d = copy(tiny_survey, tmp_path)
    (d / "gps.csv").write_text("")
    site = tmp_path / "site"
    assert_user_error(run([str(d), "--site", str(site)]), site, "gps.csv", "empty")


def test_no_time_overlap(tiny_survey, tmp_path):
    d = copy(tiny_survey, tmp_path)
    lines = (d / "gps.csv").read_text().splitlines()
    shifted = [lines[0]] + [",".join([f"{float(r.split(',')[0]) + 3600:.3f}", *r.split(",")[1:]]) for r in lines[1:]]
    (d / "gps.csv").write_text("\n".join(shifted) + "\n")
    site = tmp_path / "site"
    assert_user_error(run([str(d), "--site", str(site)]), site, "gps.csv", "overlap")


def test_time_offset_option_can_break_overlap(tiny_survey, tmp_path):
    site = tmp_path / "site"
    assert_user_error(run([str(tiny_survey), "--site", str(site), "--time-offset", "-3600"]), site, "gps.csv", "overlap")


def test_non_monotonic_gps_times(tiny_survey, tmp_path):
    d = copy(tiny_survey, tmp_path)
    lines = (d / "gps.csv").read_text().splitlines()
    lines[5], lines[6] = lines[6], lines[5]
    (d / "gps.csv").write_text("\n".join(lines) + "\n")
    site = tmp_path / "site"
    assert_user_error(run([str(d), "--site", str(site)]), site, "gps.csv", "non-monotonic")


def test_non_monotonic_timestamps_txt(tiny_survey, tmp_path):
    d = copy(tiny_survey, tmp_path)
    times = [float(p.name[: -len(p.suffix)]) for p in sorted((d / "scans").iterdir())]
    times[4], times[5] = times[5], times[4]
    (d / "timestamps.txt").write_text("".join(f"{t:.6f}\n" for t in times))
    site = tmp_path / "site"
    assert_user_error(run([str(d), "--site", str(site)]), site, "timestamps.txt")


def test_unknown_scan_file_type(tiny_survey, tmp_path):
    d = copy(tiny_survey, tmp_path)
    (d / "scans" / "notes.docx").write_text("hello")
    site = tmp_path / "site"
    assert_user_error(run([str(d), "--site", str(site)]), site, "scans", "unknown")


def test_unknown_survey_type(tmp_path):
    f = tmp_path / "survey.zip"
    f.write_bytes(b"PK")
    site = tmp_path / "site"
    assert_user_error(run([str(f), "--site", str(site)]), site, "survey.zip", "unknown survey type")


def _bag_without_clouds(path: Path) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    String = ts.types["std_msgs/msg/String"]
    with Writer(path) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        w.write(conn, 1_718_000_000_000_000_000, ts.serialize_ros1(String(data="no clouds here"), conn.msgtype))


def test_bag_without_the_topics(tmp_path):
    bag = tmp_path / "empty.bag"
    _bag_without_clouds(bag)
    site = tmp_path / "site"
    assert_user_error(run([str(bag), "--site", str(site)]), site, "empty.bag", "PointCloud2")


def test_bag_named_topic_missing(tiny_survey, tmp_path):
    from sitemap.io import open_survey
    from sitemap.io.bagwrite import write_bag

    bag = write_bag(open_survey(tiny_survey), tmp_path / "s.bag", "ros1")
    site = tmp_path / "site"
    assert_user_error(run([str(bag), "--site", str(site), "--cloud-topic", "/nope"]), site, "s.bag", "/nope")


def test_bad_options(tiny_survey, tmp_path):
    site = tmp_path / "site"
    assert_user_error(run([str(tiny_survey), "--site", str(site), "--lever-arm", "1,2"]), site, "--lever-arm")
    assert_user_error(run([str(tiny_survey), "--site", str(site), "--voxel", "0"]), site, "--voxel")
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("register:\n  graph:\n    robust: sometimes\n")
    assert_user_error(run([str(tiny_survey), "--site", str(site), "--config", str(cfg)]), site, "bad.yaml", "robust")
    cfg.write_text("survey:\n  max_range_m: -1\n")
    assert_user_error(run([str(tiny_survey), "--site", str(site), "--config", str(cfg)]), site, "bad.yaml", "max_range_m")


def test_site_is_a_file(tiny_survey, tmp_path):
    site = tmp_path / "site"
    site.write_text("x")
    r = run([str(tiny_survey), "--site", str(site)])
    assert r.exit_code != 0 and "site" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_survey_without_motion_cannot_be_georeferenced(tmp_path):
    from sitemap.synth import SynthConfig, make_survey

    d = tmp_path / "still"
    make_survey(d, SynthConfig(duration_s=3.0, sweep_period_s=0.5, speed_m_s=0.01, beams=64, columns=256, design_kml=False))
    site = tmp_path / "site"
    assert_user_error(run([str(d), "--site", str(site)]), site, "gps.csv", "heading")
