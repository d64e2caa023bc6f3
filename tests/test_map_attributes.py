"""map.laz keeps the sweeps' intensity and GPS time: readers carry intensity, the voxel
map averages both exactly, deskewing keeps track of which points survive, and a
registered synthetic survey's map has the intensities and times the survey had."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from pipelines.cli import app
from sitemap.io.map_laz import read_map_laz, write_map_laz
from sitemap.io.sweeps import RawCloud, las_intensity, make_sweep
from sitemap.registration.mapping import VoxelMap


def test_voxel_map_attribute_means_are_exact_across_chunks():
    rng = np.random.default_rng(11)
    pts = rng.uniform(0, 3, (20_000, 3))
    vals = np.column_stack([rng.uniform(0, 65535, len(pts)), 1.7e9 + rng.uniform(0, 100, len(pts))])
    vm = VoxelMap(0.5, chunk_points=3_000, attributes=2)
    for a in range(0, len(pts), 1_700):
        vm.add(pts[a : a + 1_700], vals[a : a + 1_700])
    cent = vm.centroids()
    means = vm.means()
    # Truth by grouping the points per voxel independently (numpy unique over cell triples).
    cells = np.floor(pts / 0.5).astype(np.int64)
    uniq, inv = np.unique(cells, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = np.bincount(inv)
    want_i = np.bincount(inv, weights=vals[:, 0]) / n
    want_t = np.bincount(inv, weights=vals[:, 1]) / n
    want_xyz = np.column_stack([np.bincount(inv, weights=pts[:, a]) / n for a in range(3)])
    order = np.lexsort(want_xyz.T[::-1])
    got_order = np.lexsort(cent.T[::-1])
    assert len(cent) == len(uniq)
    assert np.allclose(cent[got_order], want_xyz[order], atol=1e-9)
    assert np.allclose(means[0][got_order], want_i[order], rtol=1e-12)
    assert np.allclose(means[1][got_order], want_t[order], rtol=0, atol=1e-5)


def test_intensity_scale_of_readers():
    assert np.array_equal(las_intensity(np.array([0, 300, 65535], np.uint16)), [0, 300, 65535])
    assert np.allclose(las_intensity(np.array([0.0, 0.5, 1.0], np.float32)), [0, 32767.5, 65535])  # normalised floats
    assert np.allclose(las_intensity(np.array([3.0, 250.0, 1e6])), [3.0, 250.0, 65535])  # raw floats kept, clipped
    raw = RawCloud(np.array([[1.0, 0, 0], [0, 0, 0], [2.0, 0, 0]]), intensity=np.array([0.25, 0.5, 1.0], np.float32))
    sw = make_sweep(raw, 10.0, "s", 0)  # the all-zero point (no return) goes, its intensity with it
    assert np.allclose(sw.intensity, [0.25 * 65535, 65535])


def test_map_laz_round_trips_intensity_and_gps_time(tmp_path):
    rng = np.random.default_rng(2)
    xyz = np.array([4_300_000.0, 600_000.0, 4_650_000.0]) + rng.uniform(-50, 50, (1000, 3))
    inten = rng.uniform(0, 65535, 1000)
    t = 1.718e9 + rng.uniform(0, 60, 1000)
    write_map_laz(tmp_path / "map.laz", xyz, gps_time=t, intensity=inten)
    m = read_map_laz(tmp_path / "map.laz")
    assert np.array_equal(m.intensity, np.round(inten).astype(np.uint16))
    assert np.allclose(m.gps_time, t, atol=1e-6)


def test_range_keeper_keeps_exactly_kiss_icps_points_and_says_which():
    from kiss_icp.preprocess import get_preprocessor

    from sitemap.registration.config import OdometryConfig
    from sitemap.registration.odometry import RangeKeeper, deskew, kiss_config
    from sitemap.types import Sweep

    rng = np.random.default_rng(4)
    d = rng.normal(size=(5000, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.5, 60.0, (5000, 1))
    sw = Sweep(time=5.0, points=pts, times=np.sort(rng.uniform(0, 0.1, 5000)), intensity=np.arange(5000, dtype=np.float32))
    kc = kiss_config(OdometryConfig(), 2.0, 40.0)
    motion = np.eye(4)
    motion[:3, 3] = [0.4, 0.1, 0.0]
    want = deskew(get_preprocessor(kc), sw, motion, 0.2)  # KISS-ICP's own range filter
    got, kept = RangeKeeper(kc).deskew(sw, motion, 0.2)
    assert np.allclose(got, want, atol=1e-9)
    assert kept.sum() == len(want) and 0 < kept.sum() < len(pts)
    # The kept points are those within the limits (raw range differs from the deskewed one by < motion).
    r = np.linalg.norm(pts, axis=1)
    assert np.all((r[kept] > 2.0 - 0.5) & (r[kept] < 40.0 + 0.5))


@pytest.fixture(scope="module")
def registered(tmp_path_factory):
    from sitemap.synth import SynthConfig, make_survey

    d = tmp_path_factory.mktemp("attrs")
    survey = d / "survey"
    make_survey(survey, SynthConfig(duration_s=5.0, sweep_period_s=0.5, beams=64, columns=512, design_kml=False))
    r = CliRunner().invoke(app, ["register", str(survey), "--site", str(d / "site"), "--quiet"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return survey, d / "site"


@pytest.mark.slow  # synthesises and registers a survey (~30 s on a shared machine)
def test_registered_map_keeps_the_surveys_intensities_and_gps_times(registered):
    import laspy

    survey, site = registered
    scans = sorted((survey / "scans").iterdir())
    ints = np.concatenate([np.asarray(laspy.read(p).intensity, dtype=np.float64) for p in scans])
    times = np.concatenate([np.asarray(laspy.read(p).gps_time, dtype=np.float64) for p in scans])
    m = read_map_laz(site / "map.laz")
    assert m.intensity is not None and m.gps_time is not None and len(m.intensity) == len(m.xyz)
    # Voxel means of the returns: within the range of the returns, and not all zero.
    assert ints.min() <= m.intensity.min() and m.intensity.max() <= ints.max()
    assert np.mean(m.intensity > 0) > 0.99
    assert abs(np.median(m.intensity) - np.median(ints)) < 0.25 * np.median(ints)
    # The scans' gps_time is the LiDAR clock; the map's is the GPS clock (t_lidar - time_offset_s).
    import yaml

    offset = float((yaml.safe_load((survey / "survey.yaml").read_text()) or {}).get("time_offset_s", 0.0))
    assert times.min() - offset - 1e-3 <= m.gps_time.min() and m.gps_time.max() <= times.max() - offset + 1e-3
    report = json.loads((site / "register_report.json").read_text())
    assert report  # the stage finished normally
