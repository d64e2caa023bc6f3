"""rasterize: bit-identical output whatever the chunking, workers or scheduler; tiles
agree with one big tile; bad input fails with one line and leaves no file behind."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np
import pytest
from pyproj import CRS
from test_raster_site import AnalyticSite, make_cloud, write_ecef_laz
from typer.testing import CliRunner

from pipelines.cli import app
from sitemap.raster.config import RasterConfig
from sitemap.raster.rasterize import BANDS, rasterize

DATA = Path(__file__).parent / "data" / "aerial"


@pytest.fixture(scope="module")
def small_laz(tmp_path_factory) -> Path:
    site = AnalyticSite()
    enu = make_cloud(site, density=150.0, seed=3)
    return write_ecef_laz(tmp_path_factory.mktemp("det") / "map.laz", enu, site.frame)


def _bits(grid) -> dict[str, bytes]:
    return {n: np.ascontiguousarray(grid[n], dtype=np.float32).tobytes() for n in BANDS}


def test_bit_identical_chunks_and_workers(small_laz):
    n = laspy.open(small_laz).header.point_count
    # Small tiles so several tiles and halo rings are exercised.
    one = rasterize(small_laz, RasterConfig(chunk_points=n + 1, tile_cells=128), workers=1)
    many = rasterize(small_laz, RasterConfig(chunk_points=max(1, n // 17), tile_cells=128), workers=2)
    assert one.report["chunks"] == 1 and many.report["chunks"] >= 17
    assert one.report["read_parts"] == 1 and many.report["read_parts"] == 8  # read by this process and a worker process
    assert one.report["tiles"]["with_points"] > 4
    assert one.grid.same_grid(many.grid)
    a, b = _bits(one.grid), _bits(many.grid)
    for name in BANDS:
        assert a[name] == b[name], f"band {name} differs"


def test_dense_tiles_reduced_in_bands_give_the_same_bits(small_laz):
    # tile_points far below a tile's points: pass 2 reduces every tile a band of rows at a time
    ref = rasterize(small_laz, RasterConfig(tile_cells=128), workers=1)
    banded = rasterize(small_laz, RasterConfig(tile_cells=128, tile_points=4_000), workers=2)
    a, b = _bits(ref.grid), _bits(banded.grid)
    assert all(a[n] == b[n] for n in BANDS)


def test_tile_bands_cut_whole_rows_within_the_budget(tmp_path):
    from sitemap.raster.tiles import Z_BITS, encode, tile_bands

    rng = np.random.default_rng(8)
    T = 64
    # uneven rows: a dense band of rows in the middle, sparse elsewhere
    rows = np.concatenate([rng.integers(0, T, 3_000), rng.integers(20, 24, 6_000)])
    cells = rows * T + rng.integers(0, T, rows.size)
    keys = encode(cells, rng.integers(-(10**6), 10**6, rows.size))
    parts = [tmp_path / f"pts_0_0_{k}.bin" for k in range(3)]
    for k, chunk in enumerate(np.array_split(keys, 3)):
        chunk.tofile(parts[k])
    per_row = np.bincount(rows, minlength=T)
    bands = list(tile_bands(parts, T, 1_000, tmp_path / "scratch"))
    assert len(bands) > 5
    assert np.array_equal(np.concatenate(bands), np.sort(keys))  # every key once, in sorted order
    seen_rows = [set(((b >> Z_BITS) // T).tolist()) for b in bands]
    for i, r in enumerate(seen_rows):
        assert all(not (r & other) for other in seen_rows[i + 1 :])  # no row split between bands
        assert bands[i].size <= 1_000 or len(r) == 1  # within budget unless one row alone exceeds it
        assert bands[i].size <= max(1_000, per_row.max())
    assert not any((tmp_path / "scratch").iterdir())  # band files removed


def test_bit_identical_three_workers(small_laz):
    n = laspy.open(small_laz).header.point_count
    ref = rasterize(small_laz, RasterConfig(tile_cells=128), workers=1)
    got = rasterize(small_laz, RasterConfig(tile_cells=128, chunk_points=max(1, n // 40)), workers=3)
    assert got.report["read_parts"] == 12
    a, b = _bits(ref.grid), _bits(got.grid)
    assert all(a[k] == b[k] for k in BANDS)


def test_bit_identical_on_distributed(small_laz, tmp_path):
    distributed = pytest.importorskip("distributed")
    ref = rasterize(small_laz, RasterConfig(tile_cells=128), workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            address = client.scheduler.address
            got = rasterize(small_laz, RasterConfig(tile_cells=128, chunk_points=50_000), scheduler=address, tmp_dir=tmp_path)
    assert got.report["scheduler"] == address
    assert got.report["read_parts"] == 3  # 190 k points in parts of >= 50 k on the cluster's 2 threads
    a, b = _bits(ref.grid), _bits(got.grid)
    assert all(a[n] == b[n] for n in BANDS)


def test_tiles_agree_with_one_big_tile(small_laz):
    # The halo is wide enough that tiling does not change the answer (up to the last
    # bits of running-sum box filters).
    small = rasterize(small_laz, RasterConfig(tile_cells=96), workers=2).grid
    big = rasterize(small_laz, RasterConfig(tile_cells=1024), workers=1).grid
    for name in ("elevation", "ground", "count", "elevation_min", "filled"):
        np.testing.assert_allclose(small[name], big[name], atol=1e-4, equal_nan=True, err_msg=name)
    assert np.mean(small["traversable"] == big["traversable"]) > 0.9995


def _empty_las(path: Path) -> Path:
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.add_crs(CRS.from_epsg(4978))
    laspy.LasData(header).write(path)
    return path


def _run(args: list[str]):
    return CliRunner().invoke(app, ["rasterize", "--quiet", *args])


def _assert_clean_failure(res, site: Path, needle: str):
    assert res.exit_code != 0
    err = (res.stderr if hasattr(res, "stderr") else res.output).strip()
    assert len(err.splitlines()) == 1, err
    assert needle in err, err
    if site.exists() and site.is_dir():
        left = [p.name for p in site.iterdir()]
        assert not any(n.startswith(("terrain", "rasterize_report", ".terrain", "sitemap-rasterize")) for n in left), left


@pytest.mark.parametrize(
    "case",
    ["no_crs", "empty", "outside_bounds", "zero_resolution", "negative_resolution", "unwritable", "missing", "not_las"],
)
def test_bad_input(case, tmp_path, small_laz):
    site = tmp_path / "site"
    if case == "no_crs":
        res, needle = _run([str(DATA / "simple.las"), "--site", str(site)]), "simple.las: has no CRS record (neither WKT nor GeoTIFF VLR); set --crs"
    elif case == "empty":
        f = _empty_las(tmp_path / "empty.laz")
        res, needle = _run([str(f), "--site", str(site)]), "empty.laz: contains no points"
    elif case == "outside_bounds":
        res, needle = _run([str(small_laz), "--site", str(site), "--bounds", "0,0,10,10"]), "lie outside --bounds"
    elif case == "zero_resolution":
        res, needle = _run([str(small_laz), "--site", str(site), "--resolution", "0"]), "--resolution must be > 0"
    elif case == "negative_resolution":
        res, needle = _run([str(small_laz), "--site", str(site), "--resolution", "-0.5"]), "--resolution must be > 0"
    elif case == "unwritable":
        blocker = tmp_path / "file"
        blocker.write_text("x")
        site = blocker / "site"  # a directory can't be made under a file, even by root
        res, needle = _run([str(small_laz), "--site", str(site)]), "site"
    elif case == "missing":
        res, needle = _run([str(tmp_path / "nope.laz"), "--site", str(site)]), "nope.laz: file not found"
    else:
        f = tmp_path / "junk.laz"
        f.write_bytes(b"not a point cloud at all" * 10)
        res, needle = _run([str(f), "--site", str(site)]), "junk.laz: not a readable LAS/LAZ"
    _assert_clean_failure(res, site, needle)


def test_library_errors_name_parameters_not_options(small_laz, tmp_path):
    """The library says ``bounds``/``scheduler``; only the CLI says ``--bounds``/``--scheduler``."""
    from sitemap.errors import SitemapError

    with pytest.raises(SitemapError) as e:
        rasterize(small_laz, RasterConfig(), bounds=(0.0, 0.0, 10.0, 10.0))
    assert e.value.param == "bounds" and "outside bounds" in str(e.value) and "--" not in e.value.problem
    with pytest.raises(SitemapError) as e:
        rasterize(small_laz, RasterConfig(), bounds=(5.0, 0.0, 1.0, 10.0))
    assert e.value.problem.startswith("bounds: need xmin < xmax") and "--" not in e.value.problem
    with pytest.raises(SitemapError) as e:
        rasterize(small_laz, RasterConfig(), scheduler="tcp://127.0.0.1:9", tmp_dir=tmp_path)
    assert e.value.param == "scheduler" and "--" not in e.value.problem
    res = _run([str(small_laz), "--site", str(tmp_path / "s"), "--scheduler", "tcp://127.0.0.1:9"])
    _assert_clean_failure(res, tmp_path / "s", "--scheduler tcp://127.0.0.1:9: cannot connect")


def test_output_is_directory_fails_cleanly(tmp_path, small_laz):
    site = tmp_path / "site"
    (site / "terrain.tif").mkdir(parents=True)
    res = _run([str(small_laz), "--site", str(site)])
    assert res.exit_code != 0 and "terrain.tif: output path is a directory" in res.stderr
    assert not (site / "rasterize_report.json").exists() and not (site / "terrain.png").exists()


def test_bounds_crop(tmp_path, small_laz):
    ref = rasterize(small_laz, RasterConfig(), workers=1)
    x0, y0, x1, y1 = ref.grid.bounds
    box = (x0 + 5.0, y0 + 5.0, x0 + 15.0, y0 + 12.0)
    got = rasterize(small_laz, RasterConfig(), workers=1, bounds=box)
    assert got.grid.shape == (70, 100)
    assert got.report["points"]["outside_bounds"] > 0
    r0 = int(round((ref.grid.transform.f - got.grid.transform.f) / 0.1))
    c0 = int(round((got.grid.transform.c - ref.grid.transform.c) / 0.1))
    # Per-cell statistics do not depend on the crop.
    np.testing.assert_array_equal(got.grid["count"], ref.grid["count"][r0 : r0 + 70, c0 : c0 + 100])
