"""rasterize refuses what makes no sense before allocating: a grid far larger or sparser than
the points (with a suggested resolution), garbage or truncated headers, coordinates outside
the CRS's area of use (a warning), heights off the Earth (an error); --resolution auto; and
SIGTERM cleans up like Ctrl-C. Random points: seed 5."""

from __future__ import annotations

import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import laspy
import numpy as np
import pytest
from pyproj import CRS
from typer.testing import CliRunner

from pipelines.cli import app
from sitemap.errors import SitemapError
from sitemap.raster.config import RasterConfig
from sitemap.raster.inputs import NICE_STEPS, auto_resolution
from sitemap.raster.rasterize import rasterize

SEED = 5
ROOT = Path(__file__).resolve().parents[1]
AERIAL = Path(__file__).parent / "data" / "aerial"


def write_las(path: Path, crs: CRS | None, x, y, z, scale: float = 0.01, version: str = "1.4") -> Path:
    header = laspy.LasHeader(point_format=6 if version == "1.4" else 3, version=version)
    header.offsets = [float(np.floor(np.min(x))), float(np.floor(np.min(y))), float(np.floor(np.min(z)))]
    header.scales = [scale] * 3
    if crs is not None:
        header.add_crs(crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.write(path)
    return path


def sparse_tile(path: Path, n: int = 100, side: float = 4000.0) -> Path:
    rng = np.random.default_rng(SEED)
    x = 466000.0 + np.r_[0.0, side, rng.uniform(0, side, n - 2)]  # two corners: the extent is side x side
    y = 5251000.0 + np.r_[0.0, side, rng.uniform(0, side, n - 2)]
    return write_las(path, CRS.from_epsg(32632), x, y, 540.0 + rng.uniform(0, 5, n))


def cli(*args: str):
    return CliRunner().invoke(app, ["rasterize", "--quiet", *args])


def one_line(res) -> str:
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_sparse_tile_stops_with_a_suggested_resolution(tmp_path):
    """100 points over 4 x 4 km at the default 0.1 m: 1.6e9 cells; stops from the header."""
    f = sparse_tile(tmp_path / "sparse.las")
    site = tmp_path / "site"
    err = one_line(cli(str(f), "--site", str(site)))
    assert "a 0.1 m grid over the header's 4,000 x 4,000 m extent is 1,600,000,000 cells for 100 points" in err
    # the suggestion: ~3 points a cell over 16 km² -> 692 m -> the nearest nice value, 500 m
    assert "set --resolution to 500" in err and "or to auto" in err
    assert not any(p.name.startswith(("terrain", "rasterize_report", "sitemap-rasterize")) for p in site.iterdir())
    with pytest.raises(SitemapError) as e:  # the library says its parameter, not the option
        rasterize(f)
    assert e.value.param == "resolution" and "set resolution to 500" in e.value.problem
    # too many cells (dense enough, but over max_cells)
    with pytest.raises(SitemapError, match="more than max_cells 1,000"):
        rasterize(f, RasterConfig(resolution=100.0, max_cells=1000, min_points_per_cell=0.0))


def test_resolution_auto_takes_the_suggestion(tmp_path):
    f = sparse_tile(tmp_path / "sparse.las", n=2000, side=400.0)
    r = rasterize(f, RasterConfig(resolution="auto"))
    res = r.report["resolution"]["metres"]
    # sqrt(400² x 3 / 2000) = 15.5 m -> 20 m (log-nearest of 10, 20, 25...)
    assert res == 20.0 and r.report["resolution"]["chosen_by"].startswith("auto")
    assert r.grid.resolution == 20.0
    est = r.report["resolution"]["header_estimate"]
    assert 2.0 <= est["points_per_cell"] <= 6.25


def test_auto_resolution_is_nice_and_near_the_density():
    for n, side in ((100, 4000.0), (10**6, 50.0), (37805, 1000.0), (12345, 77.0)):
        res = auto_resolution((0.0, 0.0, side, side), n, 3.0, 300_000_000)
        mantissa = res / 10 ** np.floor(np.log10(res))
        assert any(np.isclose(mantissa, s) for s in NICE_STEPS)
        per_cell = n * res**2 / side**2
        assert 3.0 / 2.6 < per_cell < 3.0 * 2.6  # within one step of the target either way


@pytest.mark.parametrize(
    "name, crs",
    [("autzen_trim.laz", None), ("append-bug.laz", None), ("file_with_both_wkt_and_geotiff_vlrs.las", None), ("simple.las", "autzen")],
)
def test_resolution_auto_rasterizes_every_shared_aerial_tile(name, crs):
    from sitemap.raster.source import open_cloud

    wkt = open_cloud(AERIAL / "autzen_trim.laz").crs.to_wkt() if crs else None  # simple.las is an Autzen subset without a CRS
    r = rasterize(AERIAL / name, RasterConfig(resolution="auto", crs=wkt), workers=1)
    est = r.report["resolution"]["header_estimate"]
    assert r.report["crs"]["units"]["horizontal"] == "metre"
    assert 1.0 <= est["points_per_cell"] <= 8.0
    assert r.report["coverage"]["measured_cells"] > 0
    print(
        f"{name}: auto {r.report['resolution']['metres']} m, {est['points_per_cell']:.2f} points a cell, covered {r.report['coverage']['covered_fraction']:.2f}"
    )


def _bad_files(tmp: Path) -> dict[str, Path]:
    las = (AERIAL / "file_with_both_wkt_and_geotiff_vlrs.las").read_bytes()
    laz = (AERIAL / "autzen_trim.laz").read_bytes()
    out = {}
    out["truncated.las"] = las[: len(las) // 2]
    out["truncated.laz"] = laz[: len(laz) // 2]
    out["short_header.las"] = las[:150]
    rng = np.random.default_rng(SEED)
    g = bytearray(las)
    g[4:375] = rng.integers(0, 256, 371, dtype=np.uint8).tobytes()  # keep the "LASF" signature
    out["garbage_header.las"] = bytes(g)
    m = bytearray(las)  # LAS 1.4: 64-bit point count at byte 247, legacy 32-bit at 107
    struct.pack_into("<Q", m, 247, struct.unpack_from("<Q", m, 247)[0] * 10)
    out["more_points.las"] = bytes(m)
    z = bytearray(laz)  # LAS 1.2: point count at byte 107
    struct.pack_into("<I", z, 107, struct.unpack_from("<I", z, 107)[0] * 10)
    out["more_points.laz"] = bytes(z)
    rng = np.random.default_rng(SEED)  # a metric tile whose header claims max x 1000 km away (byte 179, float64)
    small = write_las(
        tmp / "small.las", CRS.from_epsg(32632), 466000 + rng.uniform(0, 20, 500), 5251000 + rng.uniform(0, 20, 500), 540 + rng.uniform(0, 1, 500)
    )
    b = bytearray(small.read_bytes())
    struct.pack_into("<d", b, 179, 1466000.0)
    out["huge_bounds.las"] = bytes(b)
    paths = {}
    for name, data in out.items():
        (tmp / name).write_bytes(data)
        paths[name] = tmp / name
    return paths


@pytest.mark.parametrize(
    "name, needle",
    [
        ("truncated.las", "truncated?"),
        ("truncated.laz", "cannot decode points"),
        ("short_header.las", "not a readable LAS/LAZ file"),
        ("garbage_header.las", "not a readable LAS/LAZ file"),
        ("more_points.las", "header says 254080 points but the file holds at most 25408"),
        ("more_points.laz", "cannot decode points"),
        ("huge_bounds.las", "cells for 500 points"),
    ],
)
def test_garbage_or_truncated_header_is_one_line(name, needle, tmp_path):
    f = _bad_files(tmp_path)[name]
    site = tmp_path / "site"
    err = one_line(cli(str(f), "--site", str(site), "-j", "2", "--resolution", "0.5"))
    assert err.startswith(f"sitemap rasterize: error: {f}: ") and needle in err, err
    assert not any(p.name.startswith(("terrain", "rasterize_report", "sitemap-rasterize")) for p in site.iterdir())


def test_outside_area_of_use_warns_naming_both(tmp_path):
    """UTM 32N coordinates labelled Swiss LV95 (EPSG:2056): the centre lands far outside Switzerland."""
    rng = np.random.default_rng(SEED)
    x, y = 466000.0 + rng.uniform(0, 50, 5000), 5251000.0 + rng.uniform(0, 50, 5000)
    f = write_las(tmp_path / "mislabelled.las", CRS.from_epsg(2056), x, y, 540.0 + rng.uniform(0, 0.05, 5000))
    r = rasterize(f, RasterConfig(resolution=1.0, crs="EPSG:32632"))
    w = " ".join(r.report["warnings"])
    assert "CH1903+ / LV95" in w and "area of use" in w and "lon " in w and "lat " in w


def test_heights_off_the_earth_are_an_error(tmp_path):
    """UTM coordinates read as ECEF (a wrong --crs): about -5 800 km ellipsoidal."""
    rng = np.random.default_rng(SEED)
    x, y = 466000.0 + rng.uniform(0, 50, 1000), 5251000.0 + rng.uniform(0, 50, 1000)
    f = write_las(tmp_path / "nocrs.las", None, x, y, 540.0 + rng.uniform(0, 1, 1000))
    err = one_line(cli(str(f), "--site", str(tmp_path / "s"), "--crs", "EPSG:4978"))
    assert "not on the Earth" in err and "--crs" in err


def test_sigterm_removes_the_spill_folder(tmp_path):
    """A read long enough to catch: Autzen at 0.2 m with one worker."""
    site = tmp_path / "site"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [
        sys.executable,
        "-m",
        "pipelines.cli",
        "rasterize",
        str(AERIAL / "autzen_trim.laz"),
        "--site",
        str(site),
        "--resolution",
        "0.2",
        "-j",
        "1",
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if site.is_dir() and any(p.name.startswith("sitemap-rasterize-") for p in site.iterdir()):
                break
            time.sleep(0.05)
        assert proc.poll() is None, "finished before it could be interrupted"
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "interrupted" in err
    assert not any(p.name.startswith(("sitemap-rasterize-", "terrain")) for p in site.iterdir())
    shutil.rmtree(site, ignore_errors=True)
