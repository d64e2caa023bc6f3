"""ROS 1 and ROS 2 bags (sqlite3, mcap) as a :class:`~sitemap.io.survey.Survey`, through ``rosbags``.

No ROS installation: ``rosbags.highlevel.AnyReader`` reads ROS 1 ``.bag`` files,
ROS 2 bag directories and bare ``.db3`` / ``.mcap`` storage files. Sweeps come
from a ``sensor_msgs/msg/PointCloud2`` topic, fixes from a
``sensor_msgs/msg/NavSatFix`` topic; both are found by message type unless named.
Times are ``header.stamp``.

NavSatFix has no float/fixed RTK distinction, so its status maps to fix codes as
follows (documented in docs/survey_input.md): NO_FIX → 0, FIX → 1, SBAS_FIX → 1,
GBAS_FIX → 4 (fixed RTK), or 2 (float RTK) when the reported horizontal std
exceeds ``FLOAT_RTK_STD_M``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sitemap.errors import SitemapError
from sitemap.io.survey import Survey, SurveyConfig, load_survey_config
from sitemap.io.sweeps import RawCloud, check_strictly_increasing, make_sweep, pick_intensity_field, pick_time_field
from sitemap.types import GpsFixes, Sweep

CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
FIX_TYPE = "sensor_msgs/msg/NavSatFix"

# RTK fixed solutions report centimetres, float solutions decimetres and more.
FLOAT_RTK_STD_M = 0.1

# sensor_msgs/PointField datatypes -> numpy type codes.
POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def stamp_s(stamp: object) -> float:
    """A ROS time (``sec``, ``nanosec``) in float64 seconds."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9  # type: ignore[attr-defined]


def decode_pointcloud2(msg: object) -> RawCloud:
    """x, y, z and the per-point time field of a PointCloud2, with numpy from the field layout.

    Honours ``is_bigendian``, padding within ``point_step`` and at row ends
    (``row_step``), and organised clouds (``height`` > 1, flattened).
    """
    fields = {f.name: f for f in msg.fields}  # type: ignore[attr-defined]
    if not {"x", "y", "z"} <= fields.keys():
        raise ValueError(f"PointCloud2 has no x, y, z fields (fields: {', '.join(fields)})")
    tf = pick_time_field(list(fields))
    inf = pick_intensity_field(list(fields))
    wanted = ["x", "y", "z"] + ([tf] if tf else []) + ([inf] if inf else [])
    order = ">" if msg.is_bigendian else "<"  # type: ignore[attr-defined]
    formats = []
    for name in wanted:
        code = POINTFIELD_DTYPES.get(int(fields[name].datatype))
        if code is None:
            raise ValueError(f"field {name} has unknown datatype {fields[name].datatype}")
        formats.append(order + code)
    step, width, height = int(msg.point_step), int(msg.width), int(msg.height)  # type: ignore[attr-defined]
    dtype = np.dtype({"names": wanted, "formats": formats, "offsets": [int(fields[n].offset) for n in wanted], "itemsize": step})
    row_step = int(msg.row_step)  # type: ignore[attr-defined]
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)  # type: ignore[attr-defined]
    if width * height == 0:
        return RawCloud(np.empty((0, 3)))
    if row_step < width * step or data.size < height * row_step:
        raise ValueError(f"data holds {data.size} bytes, the layout needs {height} x {row_step}")
    rows = data[: height * row_step].reshape(height, row_step)[:, : width * step]
    rec = np.frombuffer(np.ascontiguousarray(rows).tobytes(), dtype=dtype)
    xyz = np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(np.float64)
    return RawCloud(xyz, np.array(rec[tf]) if tf else None, tf, np.array(rec[inf]) if inf else None)


def navsatfix_columns(msgs: list[object]) -> dict[str, np.ndarray]:
    """GpsFixes columns from NavSatFix messages (see the module docstring for the status mapping)."""
    n = len(msgs)
    time, lat, lon, h = (np.empty(n) for _ in range(4))
    std = np.full((n, 3), np.nan)
    fix = np.zeros(n, dtype=np.int32)
    for i, m in enumerate(msgs):
        time[i] = stamp_s(m.header.stamp)  # type: ignore[attr-defined]
        lat[i], lon[i], h[i] = m.latitude, m.longitude, m.altitude  # type: ignore[attr-defined]
        if int(m.position_covariance_type) != 0:  # type: ignore[attr-defined]
            diag = np.asarray(m.position_covariance, dtype=np.float64)[[0, 4, 8]]  # type: ignore[attr-defined]
            with np.errstate(invalid="ignore"):
                std[i] = np.where(diag >= 0, np.sqrt(np.abs(diag)), np.nan)
        status = int(m.status.status)  # type: ignore[attr-defined]
        if status < 0 or not np.isfinite([lat[i], lon[i], h[i]]).all():
            fix[i] = 0
        elif status <= 1:
            fix[i] = 1
        else:
            horizontal = np.nanmax(std[i, :2]) if np.isfinite(std[i, :2]).any() else np.nan
            fix[i] = 2 if horizontal > FLOAT_RTK_STD_M else 4
    return {"time": time, "lat": lat, "lon": lon, "h": h, "std": std, "fix": fix}


def _topic_list(reader: object) -> str:
    topics = sorted({(c.topic, c.msgtype) for c in reader.connections})  # type: ignore[attr-defined]
    return ", ".join(f"{t} [{ty}]" for t, ty in topics) or "none"


def _pick_topic(reader: object, msgtype: str, wanted: str | None, param: str, path: Path) -> str:
    conns = reader.connections  # type: ignore[attr-defined]
    kind = msgtype.rsplit("/", 1)[-1]
    if wanted is not None:
        types = {c.msgtype for c in conns if c.topic == wanted}
        if not types:
            raise SitemapError(f"topic {wanted} not in the bag (topics: {_topic_list(reader)})", path)
        if types != {msgtype}:
            raise SitemapError(f"topic {wanted} holds {', '.join(sorted(types))}, not {kind}", path)
        return wanted
    found = sorted({c.topic for c in conns if c.msgtype == msgtype})
    if not found:
        raise SitemapError(f"no {kind} topic in the bag (topics: {_topic_list(reader)})", path)
    if len(found) > 1:
        raise SitemapError(f"several {kind} topics ({', '.join(found)}): choose one with {param}", path, param=param)
    return found[0]


def _config_path(path: Path) -> Path:
    """``survey.yaml`` inside a ROS 2 bag directory, else beside the bag."""
    if path.is_dir() and (path / "survey.yaml").is_file():
        return path / "survey.yaml"
    return path.parent / "survey.yaml"


class RosBagSurvey(Survey):
    """A survey recorded as a ROS 1 or ROS 2 bag."""

    def __init__(
        self,
        path: str | Path,
        cloud_topic: str | None = None,
        gps_topic: str | None = None,
        config: SurveyConfig | None = None,
    ) -> None:
        self.source = Path(path)
        self.skipped = []
        self.config = config if config is not None else load_survey_config(_config_path(self.source))
        reader = self._open()
        try:
            self.cloud_topic = _pick_topic(reader, CLOUD_TYPE, cloud_topic, "cloud_topic", self.source)
            self.gps_topic = _pick_topic(reader, FIX_TYPE, gps_topic, "gps_topic", self.source)
            self._times, self._bad = self._scan_times(reader)
            self.gps = self._read_gps(reader)
        finally:
            reader.close()
        check_strictly_increasing(self._times, f"{self.cloud_topic} stamp", self.source)

    def _open(self):  # noqa: ANN202 - an AnyReader context
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        try:
            reader = AnyReader([self.source], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
        except Exception as exc:  # AnyReaderError, sqlite3/mcap errors on truncated files
            raise SitemapError(f"cannot read bag ({type(exc).__name__}: {exc})", self.source) from exc
        return reader

    def _messages(self, reader: object, topic: str) -> Iterator[tuple[object, int, bytes]]:
        conns = [c for c in reader.connections if c.topic == topic]  # type: ignore[attr-defined]
        it = reader.messages(connections=conns)  # type: ignore[attr-defined]
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except Exception as exc:  # a truncated or corrupt storage file
                raise SitemapError(f"corrupt bag while reading {topic} ({type(exc).__name__}: {exc})", self.source) from exc
            yield item

    def _scan_times(self, reader: object) -> tuple[np.ndarray, set[int]]:
        """Header stamps of all clouds; a message that does not decode keeps its log time and is marked bad."""
        times, bad = [], set()
        for k, (conn, logtime, raw) in enumerate(self._messages(reader, self.cloud_topic)):
            try:
                times.append(stamp_s(reader.deserialize(raw, conn.msgtype).header.stamp))  # type: ignore[attr-defined]
            except Exception:  # a corrupt message: skipped when streaming
                times.append(logtime * 1e-9)
                bad.add(k)
        return np.asarray(times, dtype=np.float64), bad

    def _read_gps(self, reader: object) -> GpsFixes:
        msgs = []
        for conn, _, raw in self._messages(reader, self.gps_topic):
            try:
                msgs.append(reader.deserialize(raw, conn.msgtype))  # type: ignore[attr-defined]
            except Exception as exc:
                raise SitemapError(f"corrupt NavSatFix message {len(msgs) + 1} on {self.gps_topic}", self.source) from exc
        if not msgs:
            raise SitemapError(f"no messages on {self.gps_topic}", self.source)
        gps = GpsFixes(**navsatfix_columns(msgs), source=f"{self.source}:{self.gps_topic}")
        check_strictly_increasing(gps.time, f"{self.gps_topic} stamp", self.source)
        return gps

    def __len__(self) -> int:
        return len(self._times)

    def times(self) -> np.ndarray:
        return self._times.copy()

    def _read(self, indices: range) -> Iterator[Sweep]:
        if len(indices) == 0:
            return
        wanted, last = set(indices), indices[-1]  # indices increase (step >= 1)
        reader = self._open()
        try:
            for k, (conn, _, raw) in enumerate(self._messages(reader, self.cloud_topic)):
                if k > last:
                    break
                if k not in wanted:
                    continue
                source = f"{self.source}:{self.cloud_topic}#{k}"
                if k in self._bad:
                    self._skip(source, "message does not decode")
                    continue
                try:
                    raw_cloud = decode_pointcloud2(reader.deserialize(raw, conn.msgtype))
                except Exception as exc:  # corrupt message: skip, registration counts them
                    self._skip(source, f"corrupt PointCloud2 ({exc})")
                    continue
                sweep = make_sweep(raw_cloud, self._times[k], source, k)
                if len(sweep.points) == 0:
                    self._skip(source, "no valid points")
                    continue
                yield sweep
                del sweep, raw_cloud, raw  # hold no sweep while reading the next one
        finally:
            reader.close()
