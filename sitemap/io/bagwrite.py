"""Write any :class:`~sitemap.io.survey.Survey` as a ROS 1 bag or a ROS 2 bag (sqlite3 or mcap).

Used to show that a directory and its bags give the same sweeps, fixes and
trajectories, and to hand sample surveys to ROS users. Clouds are
``sensor_msgs/PointCloud2`` with x, y, z (float32 when that is exact for the
survey's first sweep, else float64) and a float64 ``time`` field (seconds after
the stamp) when the survey has per-point times; fixes are
``sensor_msgs/NavSatFix`` with a diagonal covariance from the std and a status
from the fix code (see :mod:`sitemap.io.rosbag` for the mapping back). The
survey's effective config is written as ``survey.yaml`` beside a ROS 1 bag or
inside a ROS 2 bag directory.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.survey import Survey
from sitemap.types import Sweep

BagKind = Literal["ros1", "ros2-sqlite3", "ros2-mcap"]

_FLOAT32, _FLOAT64 = 7, 8
# NavSatStatus codes for our fix codes; 2 (float) and 4 (fixed) are both GBAS,
# told apart again by their std when read back.
_STATUS = {0: -1, 1: 0, 2: 2, 4: 2}


def _stamp(ts: object, t: float) -> object:
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return ts.types["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=nanosec)  # type: ignore[attr-defined]


def _header(ts: object, t: float, frame_id: str, seq: int) -> object:
    cls = ts.types["std_msgs/msg/Header"]  # type: ignore[attr-defined]
    if "seq" in cls.__dataclass_fields__:  # ROS 1 header
        return cls(seq=seq, stamp=_stamp(ts, t), frame_id=frame_id)
    return cls(stamp=_stamp(ts, t), frame_id=frame_id)


def pointcloud2(ts: object, sweep: Sweep, xyz_dtype: np.dtype, seq: int = 0, frame_id: str = "lidar") -> object:
    """A PointCloud2 message of ``sweep`` (x, y, z in ``xyz_dtype``, float64 ``time`` if present)."""
    field = ts.types["sensor_msgs/msg/PointField"]  # type: ignore[attr-defined]
    names = [("x", xyz_dtype), ("y", xyz_dtype), ("z", xyz_dtype)]
    if sweep.times is not None:
        names.append(("time", np.dtype("<f8")))
    rec_dtype = np.dtype(names)
    rec = np.empty(len(sweep.points), dtype=rec_dtype)
    rec["x"], rec["y"], rec["z"] = sweep.points[:, 0], sweep.points[:, 1], sweep.points[:, 2]
    if sweep.times is not None:
        rec["time"] = sweep.times
    fields = [
        field(
            name=n,
            offset=rec_dtype.fields[n][1],
            datatype=_FLOAT64 if rec_dtype[n].itemsize == 8 else _FLOAT32,
            count=1,
        )
        for n, _ in names
    ]
    return ts.types["sensor_msgs/msg/PointCloud2"](  # type: ignore[attr-defined]
        header=_header(ts, sweep.time, frame_id, seq),
        height=1,
        width=len(rec),
        fields=fields,
        is_bigendian=False,
        point_step=rec_dtype.itemsize,
        row_step=rec_dtype.itemsize * len(rec),
        data=np.frombuffer(rec.tobytes(), dtype=np.uint8),
        is_dense=True,
    )


def navsatfix(ts: object, gps: object, i: int, frame_id: str = "gps") -> object:
    """The NavSatFix message of fix ``i`` of ``gps`` (a GpsFixes)."""
    status_cls = ts.types["sensor_msgs/msg/NavSatStatus"]  # type: ignore[attr-defined]
    std = np.asarray(gps.std[i], dtype=np.float64)  # type: ignore[attr-defined]
    cov = np.zeros(9)
    known = bool(np.isfinite(std).any())
    if known:
        cov[[0, 4, 8]] = std**2  # NaN stays NaN: that axis is unknown
    return ts.types["sensor_msgs/msg/NavSatFix"](  # type: ignore[attr-defined]
        header=_header(ts, float(gps.time[i]), frame_id, i),  # type: ignore[attr-defined]
        status=status_cls(status=_STATUS[int(gps.fix[i])], service=status_cls.SERVICE_GPS),  # type: ignore[attr-defined]
        latitude=float(gps.lat[i]),  # type: ignore[attr-defined]
        longitude=float(gps.lon[i]),  # type: ignore[attr-defined]
        altitude=float(gps.h[i]),  # type: ignore[attr-defined]
        position_covariance=cov,
        position_covariance_type=2 if known else 0,  # DIAGONAL_KNOWN / UNKNOWN
    )


def _events(survey: Survey) -> Iterator[tuple[float, int, object]]:
    """Sweeps and fixes merged by time (GPS times moved onto the LiDAR clock for ordering)."""
    gps = survey.gps
    fixes = ((float(gps.time[i]) + survey.config.time_offset_s, 0, i) for i in range(len(gps)))
    sweeps = ((s.time, 1, s) for s in survey.sweeps())
    return heapq.merge(fixes, sweeps, key=lambda e: (e[0], e[1]))


def _exact_in_float32(survey: Survey) -> bool:
    first = next(iter(survey.sweeps()), None)  # the first readable sweep
    if first is None:
        return True
    return bool(np.array_equal(first.points.astype(np.float32).astype(np.float64), first.points))


@contextlib.contextmanager
def _writer(kind: BagKind, path: Path) -> Iterator[tuple[object, object, object]]:
    """(writer, typestore, serialize) for ``kind``, writing ``path`` (which must not exist)."""
    from rosbags.typesys import Stores, get_typestore

    if kind == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        ts = get_typestore(Stores.ROS1_NOETIC)
        with Writer1(path) as w:
            yield w, ts, ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        ts = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
        with Writer2(path, version=9, storage_plugin=plugin) as w:
            yield w, ts, ts.serialize_cdr


def write_bag(
    survey: Survey,
    out: str | Path,
    kind: BagKind,
    cloud_topic: str = "/lidar/points",
    gps_topic: str = "/gps/fix",
    xyz_dtype: Literal["auto", "float32", "float64"] = "auto",
) -> Path:
    """Write ``survey`` to ``out``: a ``.bag`` file (``ros1``) or a ROS 2 bag directory.

    The bag appears only once complete (written under a temporary name, then
    renamed). Unreadable sweeps are left out (and recorded in ``survey.skipped``).
    Returns ``out``.
    """
    from sitemap.config import dump_yaml

    if kind not in ("ros1", "ros2-sqlite3", "ros2-mcap"):
        raise ValueError(f"unknown bag kind {kind!r}")
    out = Path(out)
    if kind != "ros1" and out.exists() and not (out / "metadata.yaml").is_file():
        raise SitemapError("exists and is not a ROS 2 bag directory: not overwriting", out)
    if kind == "ros1" and out.is_dir():
        raise SitemapError("output path is a directory", out)
    if xyz_dtype == "auto":
        xyz_dtype = "float32" if _exact_in_float32(survey) else "float64"
    dtype = np.dtype("<f4" if xyz_dtype == "float32" else "<f8")

    out.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        tmp = tmpdir / out.name
        with _writer(kind, tmp) as (w, ts, serialize):
            cloud = w.add_connection(cloud_topic, "sensor_msgs/msg/PointCloud2", typestore=ts)
            fix = w.add_connection(gps_topic, "sensor_msgs/msg/NavSatFix", typestore=ts)
            n_sweeps = 0
            for t, what, item in _events(survey):
                stamp_ns = int(round(t * 1e9))
                if what == 0:
                    w.write(fix, stamp_ns, serialize(navsatfix(ts, survey.gps, item), fix.msgtype))
                else:
                    msg = pointcloud2(ts, item, dtype, seq=n_sweeps)
                    w.write(cloud, stamp_ns, serialize(msg, cloud.msgtype))
                    n_sweeps += 1
        config_text = dump_yaml(survey.config)
        if kind == "ros1":
            os.replace(tmp, out)
            from sitemap.io.atomic import write_text_atomic

            write_text_atomic(out.parent / "survey.yaml", config_text)
        else:
            (tmp / "survey.yaml").write_text(config_text, encoding="utf-8")
            if out.exists():
                shutil.rmtree(out)
            os.replace(tmp, out)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return out
