"""Scan-file readers: every format returns known coordinates and per-point times.

Files are written by independent writers (open3d, plyfile, laspy, struct,
numpy) or are committed fixtures with known values (tests/data/io).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from sitemap.errors import SitemapError
from sitemap.io.kitti import read_kitti
from sitemap.io.pcd import read_pcd
from sitemap.io.ply import read_ply
from sitemap.io.scan_las import read_las
from sitemap.io.sweeps import make_sweep, point_times_s

DATA = Path(__file__).parent / "data" / "io"


def known_cloud(n: int = 50, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """float32-exact coordinates within 100 m (on a 1/64 m grid, so LZF finds
    something to compress) and increasing times in [0, 0.1) s."""
    rng = np.random.default_rng(seed)
    xyz = rng.integers(-6400, 6400, size=(n, 3)) / 64.0
    t = np.sort(rng.uniform(0, 0.1, size=n))
    return xyz, t


# --- PCD -------------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ["ascii", "binary", "binary_compressed"])
def test_pcd_encodings_round_trip(tmp_path: Path, encoding: str) -> None:
    from pypcd4 import Encoding, PointCloud

    xyz, t = known_cloud(1000)
    pc = PointCloud.from_points([xyz[:, 0], xyz[:, 1], xyz[:, 2], t.astype(np.float32)], ("x", "y", "z", "time"), (np.float32,) * 4)
    path = tmp_path / f"scan.{encoding}.pcd"
    pc.save(path, encoding=Encoding(encoding))
    assert f"DATA {encoding}".encode() in path.read_bytes()[:300]
    raw = read_pcd(path)
    tol = 1e-6 if encoding == "ascii" else 0.0  # ascii is printed with 10 decimals
    np.testing.assert_allclose(raw.xyz, xyz, atol=tol, rtol=0)
    assert raw.xyz.dtype == np.float64
    assert raw.time_field == "time"
    np.testing.assert_allclose(raw.time, t, atol=1e-8)


def test_pcd_binary_compressed_written_by_open3d() -> None:
    raw = read_pcd(DATA / "o3d_compressed_time.pcd")
    assert b"DATA binary_compressed" in (DATA / "o3d_compressed_time.pcd").read_bytes()[:300]
    np.testing.assert_array_equal(raw.xyz, np.arange(60).reshape(20, 3) * 0.25 - 7)
    np.testing.assert_allclose(raw.time, np.arange(20) * 0.005, atol=1e-8)


def test_pcd_binary_compressed_fresh_from_open3d(tmp_path: Path) -> None:
    import open3d as o3d

    xyz, t = known_cloud(200, seed=3)
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(xyz.astype(np.float32))
    pc.point.time = o3d.core.Tensor(t.astype(np.float32).reshape(-1, 1))
    path = tmp_path / "c.pcd"
    o3d.t.io.write_point_cloud(str(path), pc, write_ascii=False, compressed=True)
    raw = read_pcd(path)
    np.testing.assert_array_equal(raw.xyz, xyz)
    np.testing.assert_allclose(raw.time, t, atol=1e-8)


def test_pcd_ouster_layout_padding_and_ns_times() -> None:
    raw = read_pcd(DATA / "ouster_like.pcd")
    assert raw.time_field == "t"
    sweep = make_sweep(raw, 1718000000.0, "ouster_like.pcd", 0)
    # NaN point 3 and all-zero point 5 are dropped; point 0 is (0, 0, 0) too.
    kept = [1, 2, 4, 6, 7]
    np.testing.assert_array_equal(sweep.points, [[i, -i, 0.5 * i] for i in kept])
    np.testing.assert_allclose(sweep.times, [i * 1e-3 for i in kept], atol=1e-12)


def test_pcd_without_time_field(tmp_path: Path) -> None:
    import open3d as o3d

    xyz, _ = known_cloud(30)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    path = tmp_path / "plain.pcd"
    o3d.io.write_point_cloud(str(path), pc, write_ascii=True)
    raw = read_pcd(path)
    np.testing.assert_allclose(raw.xyz, xyz, atol=1e-5)
    assert raw.time is None and raw.time_field is None


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA binary\n" + b"\0" * 17,
        b"not a point cloud at all\n" * 3,
        b"VERSION 0.7\nFIELDS a b\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n",
    ],
    ids=["empty", "truncated", "garbage", "no-xyz"],
)
def test_pcd_corrupt_names_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.pcd"
    path.write_bytes(content)
    with pytest.raises(SitemapError, match="bad.pcd"):
        read_pcd(path)


def test_pcd_truncated_compressed(tmp_path: Path) -> None:
    data = (DATA / "o3d_compressed_time.pcd").read_bytes()
    path = tmp_path / "cut.pcd"
    path.write_bytes(data[: len(data) - 40])
    with pytest.raises(SitemapError, match="cut.pcd"):
        read_pcd(path)


# --- PLY -------------------------------------------------------------------------------


@pytest.mark.parametrize("byte_order", ["ascii", "<", ">"])
def test_ply_round_trip(tmp_path: Path, byte_order: str) -> None:
    from plyfile import PlyData, PlyElement

    xyz, t = known_cloud()
    vert = np.empty(len(xyz), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "u1"), ("time", "f8")])
    vert["x"], vert["y"], vert["z"], vert["intensity"], vert["time"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], 9, t
    path = tmp_path / "scan.ply"
    PlyData([PlyElement.describe(vert, "vertex")], text=byte_order == "ascii", byte_order=byte_order if byte_order != "ascii" else "=").write(str(path))
    raw = read_ply(path)
    np.testing.assert_allclose(raw.xyz, xyz, atol=1e-5 if byte_order == "ascii" else 0.0, rtol=0)
    np.testing.assert_allclose(raw.time, t, atol=1e-12 if byte_order != "ascii" else 1e-7)


def test_ply_big_endian_by_hand(tmp_path: Path) -> None:
    header = "ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nproperty float t\nend_header\n"
    pts = [(1.5, -2.25, 3.0, 0.01), (10.125, 0.0, -4.0, 0.02), (0.0, 0.0, 0.0, 0.03)]
    body = b"".join(struct.pack(">dddf", *p) for p in pts)
    path = tmp_path / "be.ply"
    path.write_bytes(header.encode() + body)
    sweep = make_sweep(read_ply(path), 100.0, str(path), 0)
    np.testing.assert_array_equal(sweep.points, [[1.5, -2.25, 3.0], [10.125, 0.0, -4.0]])
    np.testing.assert_allclose(sweep.times, [0.01, 0.02], atol=1e-8)  # float t = seconds


def test_ply_corrupt(tmp_path: Path) -> None:
    path = tmp_path / "bad.ply"
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\nend_header\n\0\0")
    with pytest.raises(SitemapError, match="bad.ply"):
        read_ply(path)


# --- LAS / LAZ -------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".las", ".laz"])
@pytest.mark.parametrize("with_time", [True, False])
def test_las_round_trip(tmp_path: Path, suffix: str, with_time: bool) -> None:
    import laspy

    rng = np.random.default_rng(5)
    xyz = np.round(rng.uniform(-80, 80, size=(100, 3)), 3)  # millimetre grid, the file's scale
    t = np.sort(rng.uniform(0, 0.1, 100))
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001] * 3
    header.offsets = [0.0] * 3
    if with_time:
        header.add_extra_dim(laspy.ExtraBytesParams(name="time", type=np.float64))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if with_time:
        las.time = t
    path = tmp_path / f"scan{suffix}"
    las.write(path)
    raw = read_las(path)
    np.testing.assert_allclose(raw.xyz, xyz, atol=1e-9, rtol=0)
    if with_time:
        assert raw.time_field == "time"
        np.testing.assert_array_equal(raw.time, t)
    else:
        assert raw.time is None


def test_las_corrupt(tmp_path: Path) -> None:
    path = tmp_path / "bad.laz"
    path.write_bytes(b"LASF" + b"\x01" * 50)
    with pytest.raises(SitemapError, match="bad.laz"):
        read_las(path)


# --- KITTI -----------------------------------------------------------------------------


def test_kitti_round_trip(tmp_path: Path) -> None:
    xyz, _ = known_cloud(64)
    rec = np.column_stack([xyz, np.full(len(xyz), 0.5)]).astype("<f4")
    path = tmp_path / "000000.bin"
    rec.tofile(path)
    raw = read_kitti(path)
    np.testing.assert_array_equal(raw.xyz, xyz)
    assert raw.time is None


def test_kitti_wrong_size(tmp_path: Path) -> None:
    path = tmp_path / "000001.bin"
    path.write_bytes(b"\0" * 18)
    with pytest.raises(SitemapError, match="000001.bin.*multiple of 16"):
        read_kitti(path)


# --- per-point time normalisation ------------------------------------------------------


def test_point_time_units() -> None:
    sweep_t = 1718000000.25
    # Ouster t: uint32 ns after the sweep
    np.testing.assert_allclose(point_times_s(np.array([0, 50_000_000], np.uint32), sweep_t), [0.0, 0.05])
    # Livox offset_time: uint64 ns
    np.testing.assert_allclose(point_times_s(np.array([10_000], np.uint64), sweep_t), [1e-5])
    # relative float seconds stay
    np.testing.assert_allclose(point_times_s(np.array([0.0, 0.099], np.float32), sweep_t), [0.0, 0.099], atol=1e-8)
    # absolute float64 seconds (Hesai timestamp) become relative
    np.testing.assert_allclose(point_times_s(np.array([sweep_t, sweep_t + 0.08]), sweep_t), [0.0, 0.08], atol=1e-6)
    # absolute uint64 ns become relative
    ns = np.array([1718000000250000000, 1718000000300000000], np.uint64)
    np.testing.assert_allclose(point_times_s(ns, sweep_t), [0.0, 0.05], atol=1e-6)


@pytest.mark.parametrize("n", [0, 1])
def test_pcd_ascii_zero_and_one_point(tmp_path: Path, n: int) -> None:
    path = tmp_path / "tiny.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS x y z time\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n" + "1.5 -2 3 0.05\n" * n
    )
    raw = read_pcd(path)
    np.testing.assert_array_equal(raw.xyz, [[1.5, -2.0, 3.0]] * n if n else np.empty((0, 3)))
    np.testing.assert_allclose(raw.time, [0.05] * n, atol=1e-8)
