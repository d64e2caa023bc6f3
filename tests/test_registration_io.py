"""map.laz and trajectory.csv: format, precision at ECEF magnitudes, CRS, atomic writes;
the running voxel map and outlier removal."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sitemap.errors import SitemapError
from sitemap.georef import LocalFrame
from sitemap.io.map_laz import read_map_laz, write_map_laz
from sitemap.io.trajectory_csv import read_trajectory_csv, write_trajectory_csv
from sitemap.registration.mapping import VoxelMap, remove_outliers
from sitemap.types import Trajectory

FRAME = LocalFrame.at(47.408, 8.507, 540.0)


def test_map_laz_is_las14_ecef_millimetres_with_wkt_crs(tmp_path):
    import laspy

    rng = np.random.default_rng(0)
    enu = rng.uniform(-80, 80, size=(5000, 3))
    ecef = FRAME.enu_to_ecef(enu)
    path = tmp_path / "map.laz"
    write_map_laz(path, ecef)
    las = laspy.read(str(path))
    h = las.header
    assert (h.version.major, h.version.minor) == (1, 4) and h.point_format.id == 6
    assert np.allclose(h.scales, 0.001)
    assert h.global_encoding.wkt, "LAS 1.4 PDRF 6 requires the WKT bit"
    vlr = [v for v in h.vlrs if v.user_id == "LASF_Projection" and v.record_id == 2112]
    assert len(vlr) == 1 and vlr[0].string.startswith("GEOCCS")
    assert h.parse_crs().to_epsg() == 4978
    back = read_map_laz(path)
    assert back.crs.to_epsg() == 4978
    # float64 round trip at 6.4e6 m: within half a millimetre (the scale), far below float32's 0.5 m
    assert back.xyz.dtype == np.float64
    assert np.abs(back.xyz - ecef).max() <= 0.0005 + 1e-9
    # the same in the local frame: sub-millimetre everywhere
    assert np.abs(FRAME.ecef_to_enu(back.xyz) - enu).max() < 0.001


def test_map_laz_failure_leaves_nothing(tmp_path):
    path = tmp_path / "map.laz"
    bad = np.array([[1.0, 2.0, np.nan]])
    with pytest.raises(ValueError):
        write_map_laz(path, bad)
    assert list(tmp_path.iterdir()) == []


def test_map_laz_replaces_atomically(tmp_path):
    path = tmp_path / "map.laz"
    write_map_laz(path, FRAME.enu_to_ecef(np.zeros((10, 3))))
    write_map_laz(path, FRAME.enu_to_ecef(np.ones((20, 3))))
    assert len(read_map_laz(path).xyz) == 20
    assert [p.name for p in tmp_path.iterdir()] == ["map.laz"]


def test_read_map_laz_errors_name_the_file(tmp_path):
    p = tmp_path / "broken.laz"
    p.write_bytes(b"not a las file")
    with pytest.raises(SitemapError, match="broken.laz"):
        read_map_laz(p)
    with pytest.raises(SitemapError, match="file not found"):
        read_map_laz(tmp_path / "missing.laz")


def test_trajectory_csv_round_trip_in_ecef(tmp_path):
    rng = np.random.default_rng(1)
    n = 50
    times = 1718000000.0 + np.arange(n) * 0.1
    enu = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    R = Rotation.from_rotvec(rng.normal(size=(n, 3))).as_matrix()
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, enu
    traj = Trajectory(times, FRAME.pose_enu_to_ecef(T), "ECEF")
    path = tmp_path / "trajectory.csv"
    write_trajectory_csv(path, traj)
    head = path.read_text().splitlines()
    assert head[0] == "time,x,y,z,qx,qy,qz,qw" and len(head) == n + 1
    back = read_trajectory_csv(path)
    assert np.allclose(back.times, times, atol=1e-6, rtol=0)
    assert np.abs(back.positions - traj.positions).max() < 1e-4  # printed to 0.01 mm
    dR = Rotation.from_matrix(np.einsum("nji,njk->nik", back.poses[:, :3, :3], traj.poses[:, :3, :3])).magnitude()
    assert dR.max() < 1e-8


def test_trajectory_csv_rejects_bad_files(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t,x,y\n1,2,3\n")
    with pytest.raises(SitemapError, match="expected header"):
        read_trajectory_csv(p)
    p.write_text("time,x,y,z,qx,qy,qz,qw\n1,2,3,4,0,0,0,x\n")
    with pytest.raises(SitemapError, match="malformed"):
        read_trajectory_csv(p)


def test_voxel_map_exact_centroids_across_chunks():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-3, 3, size=(60_000, 3))
    vm = VoxelMap(0.25, chunk_points=10_000)
    for chunk in np.array_split(pts, 17):  # uneven chunks, merged into the running map
        vm.add(chunk)
    got = vm.centroids()
    # truth: one centroid per occupied voxel of a grid anchored at the origin
    keys = np.floor(pts / 0.25).astype(np.int64)
    uk, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    truth = np.column_stack([np.bincount(inv, weights=pts[:, a]) for a in range(3)]) / np.bincount(inv)[:, None]
    assert len(got) == len(uk)
    order = np.lexsort(np.floor(got / 0.25).T[::-1])
    torder = np.lexsort(uk.T[::-1])
    assert np.allclose(got[order], truth[torder], atol=1e-9)
    # every centroid lies inside its own voxel
    assert np.array_equal(np.floor(got[order] / 0.25).astype(np.int64), uk[torder])


def test_voxel_map_coarse_cells_are_the_grid_cells_of_the_points():
    rng = np.random.default_rng(5)
    pts = rng.uniform(-7, 7, size=(50_000, 3))
    for grid in (0.1, 0.15, 0.125):  # 2x and 3x the voxel (from the keys), and no multiple
        vm = VoxelMap(0.05, chunk_points=8_000)
        for chunk in np.array_split(pts, 5):
            vm.add(chunk)
        cells = vm.cells(grid)
        cent = vm.centroids()
        # truth: two voxels share a cell exactly when their points' grid cells agree
        truth = np.floor(cent / grid).astype(np.int64)
        _, tinv = np.unique(truth, axis=0, return_inverse=True)
        pairs = np.unique(np.column_stack([cells, tinv.ravel()]), axis=0)
        assert len(pairs) == cells.max() + 1 == tinv.max() + 1


def test_outlier_removal_drops_isolated_points():
    rng = np.random.default_rng(3)
    plane = np.column_stack([rng.uniform(0, 10, 20000), rng.uniform(0, 10, 20000), rng.normal(0, 0.005, 20000)])
    stray = rng.uniform(0, 10, size=(30, 3)) + np.array([0, 0, 3.0])
    keep = remove_outliers(np.vstack([plane, stray]), 20, 2.0)
    assert not keep[-30:].any()
    assert keep[:-30].mean() > 0.97


def test_outlier_removal_on_a_coarser_grid_drops_isolated_points():
    rng = np.random.default_rng(4)
    plane = np.column_stack([rng.uniform(0, 10, 40000), rng.uniform(0, 10, 40000), rng.normal(0, 0.005, 40000)])
    stray = rng.uniform(0, 10, size=(30, 3)) + np.array([0, 0, 3.0])
    pts = np.vstack([plane, stray])
    keep = remove_outliers(pts, 12, 2.0, grid_m=0.1, weights=rng.integers(1, 5, len(pts)))
    assert not keep[-30:].any()
    assert keep[:-30].mean() > 0.97


def test_sweep_cache_gives_back_the_sweeps_within_the_range_limits():
    from sitemap.registration.sweepcache import SweepCache
    from sitemap.types import Sweep

    rng = np.random.default_rng(5)
    sweeps = []
    for i in range(5):
        pts = rng.normal(0, 40, size=(1000 + i, 3))
        times = None if i == 2 else rng.uniform(0, 0.1, len(pts))
        sweeps.append(Sweep(time=100.0 + i, points=pts, times=times, source=f"s{i}", index=2 * i))
    with SweepCache(min_range=1.0, max_range=60.0) as cache:
        for s in sweeps:
            cache.put(s)
        got = list(cache.sweeps())
        assert [g.index for g in got] == [0, 2, 4, 6, 8]
        assert [g.index for g in cache.sweeps([2, 3, 8])] == [2, 8]
    for s, g in zip(sweeps, got, strict=True):
        r = np.linalg.norm(s.points, axis=1)
        inside = (r > 1.0) & (r < 60.0)
        # every point inside the limits comes back (a margin of 1 cm beyond them too), in order
        assert inside.sum() <= len(g.points) <= ((r > 0.99) & (r < 60.01)).sum()
        kept = (r >= 0.99) & (r <= 60.01)
        assert np.abs(g.points - s.points[kept]).max() < 1e-5  # float32 at <= 60 m: 4 um
        assert g.time == s.time and g.source == s.source and g.points.dtype == np.float64
        if s.times is None:
            assert g.times is None
        else:
            assert np.abs(g.times - s.times[kept]).max() < 1e-8


def test_map_laz_written_in_chunks_keeps_every_point_and_the_bounds(tmp_path, monkeypatch):
    import laspy

    from sitemap.io import map_laz

    monkeypatch.setattr(map_laz, "WRITE_CHUNK", 1000)
    rng = np.random.default_rng(6)
    ecef = FRAME.enu_to_ecef(rng.uniform(-100, 100, (5500, 3)))
    write_map_laz(tmp_path / "m.laz", ecef, gps_time=np.arange(5500.0))
    back = read_map_laz(tmp_path / "m.laz")
    assert np.abs(back.xyz - ecef).max() <= 0.0005 + 1e-9  # millimetre integers
    assert np.array_equal(back.gps_time, np.arange(5500.0))
    h = laspy.read(tmp_path / "m.laz").header
    assert h.point_count == 5500
    assert np.allclose(h.mins, ecef.min(axis=0), atol=0.001) and np.allclose(h.maxs, ecef.max(axis=0), atol=0.001)


def test_sweep_cache_full_disk_is_a_one_line_user_error(monkeypatch):
    import errno

    from sitemap.registration import sweepcache
    from sitemap.types import Sweep

    def full(fd, data, offset):  # noqa: ANN001, ANN202
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sweepcache.os, "pwrite", full)
    with sweepcache.SweepCache() as cache, pytest.raises(SitemapError, match="No space left on device.*cache_sweeps: false"):
        cache.put(Sweep(time=0.0, points=np.ones((10, 3)), index=0))
