"""Scan file writers for the simulator: PCD (binary / ascii), PLY, LAS/LAZ, KITTI .bin.

Conventions the readers rely on: coordinates in the sensor frame (metres), an
``intensity`` field, and the per-point time as a field named ``time`` (float32,
seconds after the sweep time) in PCD and PLY and as a LAS extra-bytes dimension
named ``time``. KITTI .bin is float32 x, y, z, intensity and has no time.

PCD and PLY headers are a few fixed lines, so they are written with numpy; LAS/LAZ
go through laspy (lazrs backend). Every file is written to a temporary name and
renamed (sitemap.io.atomic).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from sitemap.io.atomic import atomic_path

SCAN_FORMATS: dict[str, str] = {"pcd": "pcd", "pcd-ascii": "pcd", "ply": "ply", "las": "las", "laz": "laz", "bin": "bin"}


def scan_name(t: float, fmt: str) -> str:
    """``<time>.<ext>`` with the sweep time in seconds, 3 decimals (e.g. 1718000000.100.pcd)."""
    return f"{t:.3f}.{SCAN_FORMATS[fmt]}"


def _records(points: np.ndarray, intensity: np.ndarray, times: np.ndarray | None) -> tuple[np.ndarray, list[str]]:
    names = ["x", "y", "z", "intensity"] + (["time"] if times is not None else [])
    rec = np.empty(points.shape[0], dtype=[(n, "<f4") for n in names])
    rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
    rec["intensity"] = intensity
    if times is not None:
        rec["time"] = times
    return rec, names


def write_pcd(path: Path, points: np.ndarray, intensity: np.ndarray, times: np.ndarray | None, ascii: bool = False) -> None:
    rec, names = _records(points, intensity, times)
    n = rec.shape[0]
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        f"FIELDS {' '.join(names)}\n"
        f"SIZE {' '.join('4' for _ in names)}\n"
        f"TYPE {' '.join('F' for _ in names)}\n"
        f"COUNT {' '.join('1' for _ in names)}\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
        f"DATA {'ascii' if ascii else 'binary'}\n"
    )
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        if ascii:
            # 9 significant digits round-trip a float32 exactly.
            np.savetxt(f, rec.view("<f4").reshape(n, len(names)), fmt="%.9g", delimiter=" ")
        else:
            f.write(rec.tobytes())


def write_ply(path: Path, points: np.ndarray, intensity: np.ndarray, times: np.ndarray | None) -> None:
    rec, names = _records(points, intensity, times)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment sitemap synth: sensor frame, time = s after sweep time\n"
        f"element vertex {rec.shape[0]}\n" + "".join(f"property float {n}\n" for n in names) + "end_header\n"
    )
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())


def write_las(path: Path, points: np.ndarray, intensity: np.ndarray, times: np.ndarray | None, sweep_time: float) -> None:
    """LAS 1.4 point format 6, 1 mm scale; gps_time = absolute point time, extra dim ``time`` = s after sweep.

    Intensity is stored with 8-bit resolution (x 257 into LAS's 16 bits), like the
    8-bit reflectivity of most spinning LiDARs; finer steps only cost LAZ space.
    """
    import laspy

    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([1e-3, 1e-3, 1e-3])  # 1 mm: well below the 1.5 cm range noise
    header.offsets = np.zeros(3)
    header.generating_software = "sitemap synth"
    header.system_identifier = "sitemap synthetic LiDAR"
    # A fixed date (from the sweep time) keeps the files byte-identical for a seed.
    header.creation_date = dt.datetime.fromtimestamp(sweep_time, tz=dt.UTC).date()
    if times is not None:
        header.add_extra_dim(laspy.ExtraBytesParams(name="time", type=np.float32, description="s after sweep time"))
    las = laspy.LasData(header)
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    las.intensity = (np.round(np.clip(intensity, 0, 1) * 255) * 257).astype(np.uint16)
    if times is not None:
        las.time = times.astype(np.float32)
        las.gps_time = sweep_time + times
    else:
        las.gps_time = np.full(points.shape[0], sweep_time)
    with atomic_path(path) as tmp:
        las.write(str(tmp), do_compress=path.suffix.lower() == ".laz")


def write_bin(path: Path, points: np.ndarray, intensity: np.ndarray) -> None:
    rec, _ = _records(points, intensity, None)
    with atomic_path(path) as tmp:
        tmp.write_bytes(rec.tobytes())


def write_scan(path: Path, fmt: str, points: np.ndarray, intensity: np.ndarray, times: np.ndarray | None, sweep_time: float) -> None:
    """Write one sweep in ``fmt`` (a key of SCAN_FORMATS)."""
    if fmt == "pcd":
        write_pcd(path, points, intensity, times)
    elif fmt == "pcd-ascii":
        write_pcd(path, points, intensity, times, ascii=True)
    elif fmt == "ply":
        write_ply(path, points, intensity, times)
    elif fmt in ("las", "laz"):
        write_las(path, points, intensity, times, sweep_time)
    elif fmt == "bin":
        write_bin(path, points, intensity)
    else:
        raise ValueError(f"unknown scan format {fmt!r}; one of {', '.join(SCAN_FORMATS)}")
