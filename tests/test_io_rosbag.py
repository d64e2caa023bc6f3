"""ROS bags: dir == ROS 1 == ROS 2 sqlite3 == ROS 2 mcap; PointCloud2/NavSatFix decoding; bad bags."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

try:
    from test_io_survey_dir import T0, write_survey_dir
except ImportError:  # tests/ imported as a package
    from tests.test_io_survey_dir import T0, write_survey_dir

from sitemap.errors import SitemapError
from sitemap.io import open_survey
from sitemap.io.bagwrite import write_bag
from sitemap.io.rosbag import decode_pointcloud2, navsatfix_columns
from sitemap.io.survey import SurveyConfig, check_time_overlap

KINDS = {"ros1": "survey.bag", "ros2-sqlite3": "survey_sqlite3", "ros2-mcap": "survey_mcap"}


def typestore(kind: str = "ros2"):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)


def header(ts, t: float):
    cls = ts.types["std_msgs/msg/Header"]
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
    return cls(seq=0, stamp=stamp, frame_id="l") if "seq" in cls.__dataclass_fields__ else cls(stamp=stamp, frame_id="l")


def cloud_msg(
    ts, t: float, data: bytes, fields: list[tuple[str, int, int]], point_step: int, width: int, height: int = 1, row_step: int | None = None, big: bool = False
):
    pf = ts.types["sensor_msgs/msg/PointField"]
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=header(ts, t),
        height=height,
        width=width,
        fields=[pf(name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=big,
        point_step=point_step,
        row_step=row_step or point_step * width,
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=False,
    )


def fix_msg(ts, t: float, status: int, std: tuple[float, float, float] | None, lat=47.0, lon=8.0, alt=400.0):
    st = ts.types["sensor_msgs/msg/NavSatStatus"]
    cov = np.zeros(9)
    if std is not None:
        cov[[0, 4, 8]] = np.square(std)
    return ts.types["sensor_msgs/msg/NavSatFix"](
        header=header(ts, t),
        status=st(status=status, service=1),
        latitude=lat,
        longitude=lon,
        altitude=alt,
        position_covariance=cov,
        position_covariance_type=0 if std is None else 2,
    )


def custom_bag(path: Path, kind: str, topics: dict[str, tuple[str, list]]) -> Path:
    """A bag with ``topics``: name -> (msgtype, [messages]), written with rosbags' writers."""
    ts = typestore(kind)
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        writer, ser = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
        writer, ser = Writer(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    with writer as w:
        for topic, (msgtype, msgs) in topics.items():
            conn = w.add_connection(topic, msgtype, typestore=ts)
            for m in msgs:
                w.write(conn, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, ser(m, msgtype))
    return path


def simple_cloud(ts, t: float, n: int = 5, shift: float = 0.0):
    xyz = (np.arange(3 * n, dtype="<f4").reshape(n, 3) + 1 + shift).astype("<f4")
    return cloud_msg(ts, t, xyz.tobytes(), [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12, n)


# --- the same survey as directory and bags ---------------------------------------------


@pytest.fixture(scope="module")
def survey_and_bags(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("bags")
    write_survey_dir(root / "dir", n=7)
    survey = open_survey(root / "dir")
    bags = {kind: write_bag(survey, root / name, kind) for kind, name in KINDS.items()}
    return root / "dir", bags


@pytest.mark.parametrize("kind", list(KINDS))
def test_bag_equals_directory(survey_and_bags, kind: str) -> None:
    src_path, bags = survey_and_bags
    src, bag = open_survey(src_path), open_survey(bags[kind])
    assert type(bag).__name__ == "RosBagSurvey"
    assert len(bag) == len(src) == 7
    np.testing.assert_allclose(bag.times(), src.times(), atol=1e-6, rtol=0)
    n = 0
    for a, b in zip(src.sweeps(), bag.sweeps(), strict=True):
        assert a.index == b.index
        assert np.max(np.abs(a.points - b.points)) <= 1e-3  # the bar; float32-exact data gives 0
        np.testing.assert_array_equal(a.points, b.points)
        if a.times is None:
            assert b.times is None
        else:
            np.testing.assert_allclose(b.times, a.times, atol=1e-9)
        n += 1
    assert n == 7
    np.testing.assert_allclose(bag.gps.time, src.gps.time, atol=1e-6, rtol=0)
    for name in ("lat", "lon", "h"):
        np.testing.assert_array_equal(getattr(bag.gps, name), getattr(src.gps, name))
    np.testing.assert_allclose(bag.gps.std, src.gps.std, rtol=1e-12)
    np.testing.assert_array_equal(np.isnan(bag.gps.std), np.isnan(src.gps.std))
    np.testing.assert_array_equal(bag.gps.fix, src.gps.fix)  # 0 outage, 2 float, 4 fixed survive
    assert bag.config == src.config  # survey.yaml travels with the bag
    check_time_overlap(bag)


def test_bare_storage_files(survey_and_bags) -> None:
    _, bags = survey_and_bags
    for kind, suffix in (("ros2-sqlite3", ".db3"), ("ros2-mcap", ".mcap")):
        (storage,) = bags[kind].glob(f"*{suffix}")
        bag = open_survey(storage)
        assert len(bag) == 7 and len(bag.gps) == len(open_survey(bags[kind]).gps)
        assert bag.config.lever_arm == (0.1, -0.2, 0.5)  # survey.yaml beside the storage file


def test_float64_points_keep_full_precision(tmp_path: Path) -> None:
    import laspy

    scans = tmp_path / "s" / "scans"
    scans.mkdir(parents=True)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales, header.offsets = [0.001] * 3, [0.0] * 3
    las = laspy.LasData(header)
    las.x, las.y, las.z = np.array([101.123, -55.321]), np.array([0.001, 99.999]), np.array([-3.333, 2.222])  # not float32-exact
    las.write(scans / "10.0.las")
    (tmp_path / "s" / "gps.csv").write_text("time,lat,lon,alt\n9,47,8,400\n11,47,8,400\n")
    src = open_survey(tmp_path / "s")
    bag = open_survey(write_bag(src, tmp_path / "s.bag", "ros1"))
    np.testing.assert_array_equal(next(bag.sweeps()).points, next(src.sweeps()).points)


def test_streaming_from_bag_holds_one_sweep(survey_and_bags) -> None:
    import gc
    import weakref

    _, bags = survey_and_bags
    bag = open_survey(bags["ros2-mcap"])
    refs = []
    for sweep in bag.sweeps():
        gc.collect()
        assert all(r() is None for r in refs)
        refs.append(weakref.ref(sweep.points))
        del sweep
    assert len(refs) == 7
    assert [s.index for s in bag.sweeps(1, 6, 2)] == [1, 3, 5]


def test_bag_overwrite_is_atomic(tmp_path: Path, survey_and_bags) -> None:
    src_path, _ = survey_and_bags
    src = open_survey(src_path)
    out = write_bag(src, tmp_path / "again", "ros2-sqlite3")
    write_bag(src, out, "ros2-sqlite3")  # replaces a bag directory
    assert len(open_survey(out)) == 7
    assert [p.name for p in tmp_path.iterdir()] == ["again"]  # no temporaries left
    (tmp_path / "plain").mkdir()
    with pytest.raises(SitemapError, match="plain: exists and is not a ROS 2 bag"):
        write_bag(src, tmp_path / "plain", "ros2-mcap")


# --- PointCloud2 and NavSatFix decoding ------------------------------------------------


def test_pointcloud2_padding_big_endian_rows_and_ns_time() -> None:
    ts = typestore()
    # per point: x y z (float64), 4 pad bytes, t (uint32 ns), 4 pad bytes -> point_step 36
    pts = [(1.5, -2.0, 3.25, 1000), (np.nan, np.nan, np.nan, 2000), (0.0, 0.0, 0.0, 3000), (10.0, 20.0, -30.0, 4000)]
    fields = [("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("t", 28, 6)]
    for big in (False, True):
        fmt = (">" if big else "<") + "ddd4xI4x"
        row = b"".join(struct.pack(fmt, *p) for p in pts[:2]) + b"\xee" * 8  # row padding
        row2 = b"".join(struct.pack(fmt, *p) for p in pts[2:]) + b"\xee" * 8
        msg = cloud_msg(ts, 5.0, row + row2, fields, 36, width=2, height=2, row_step=80, big=big)
        raw = decode_pointcloud2(msg)
        np.testing.assert_array_equal(raw.xyz[[0, 3]], [[1.5, -2.0, 3.25], [10.0, 20.0, -30.0]])
        assert np.isnan(raw.xyz[1]).all()
        assert raw.time_field == "t"
        np.testing.assert_array_equal(raw.time, [1000, 2000, 3000, 4000])


def test_pointcloud2_needs_xyz_and_enough_data() -> None:
    ts = typestore()
    with pytest.raises(ValueError, match="no x, y, z"):
        decode_pointcloud2(cloud_msg(ts, 1.0, b"\0" * 8, [("x", 0, 7), ("y", 4, 7)], 8, 1))
    with pytest.raises(ValueError, match="bytes"):
        decode_pointcloud2(cloud_msg(ts, 1.0, b"\0" * 20, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12, 3))


def test_navsatfix_status_and_covariance() -> None:
    ts = typestore()
    msgs = [
        fix_msg(ts, 1.0, -1, None, lat=float("nan")),  # NO_FIX -> 0
        fix_msg(ts, 2.0, 0, (1.5, 1.6, 3.0)),  # FIX -> 1 single
        fix_msg(ts, 3.0, 1, (0.8, 0.8, 1.2)),  # SBAS -> 1
        fix_msg(ts, 4.0, 2, (0.02, 0.02, 0.04)),  # GBAS, cm -> 4 fixed RTK
        fix_msg(ts, 5.0, 2, (0.3, 0.3, 0.5)),  # GBAS, dm -> 2 float RTK
        fix_msg(ts, 6.0, 2, None),  # GBAS, covariance unknown -> 4, std NaN
        fix_msg(ts, 7.0, 2, (0.0, 0.0, 0.0)),  # zero std stays zero
    ]
    cols = navsatfix_columns(msgs)
    np.testing.assert_array_equal(cols["fix"], [0, 1, 1, 4, 2, 4, 4])
    np.testing.assert_allclose(cols["std"][1], [1.5, 1.6, 3.0])
    np.testing.assert_allclose(cols["std"][3], [0.02, 0.02, 0.04])
    assert np.isnan(cols["std"][5]).all() and np.isnan(cols["std"][0]).all()
    np.testing.assert_array_equal(cols["std"][6], [0, 0, 0])
    np.testing.assert_array_equal(cols["time"], [1, 2, 3, 4, 5, 6, 7])


# --- topics --------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["ros1", "ros2-mcap"])
def test_topic_detection_and_errors(tmp_path: Path, kind: str) -> None:
    ts = typestore(kind)
    clouds = [simple_cloud(ts, T0 + 0.1 * i) for i in range(3)]
    other = [simple_cloud(ts, T0 + 0.1 * i, shift=100) for i in range(3)]
    fixes = [fix_msg(ts, T0 + 0.2 * i, 2, (0.02, 0.02, 0.04)) for i in range(3)]
    name = "b.bag" if kind == "ros1" else "b"

    only_clouds = custom_bag(tmp_path / ("a_" + name), kind, {"/os/points": ("sensor_msgs/msg/PointCloud2", clouds)})
    with pytest.raises(SitemapError, match=r"no NavSatFix topic in the bag \(topics: /os/points \[sensor_msgs/msg/PointCloud2\]\)") as err:
        open_survey(only_clouds)
    assert str(err.value).startswith(str(only_clouds))

    two = custom_bag(
        tmp_path / name,
        kind,
        {
            "/a/points": ("sensor_msgs/msg/PointCloud2", clouds),
            "/b/points": ("sensor_msgs/msg/PointCloud2", other),
            "/fix": ("sensor_msgs/msg/NavSatFix", fixes),
        },
    )
    with pytest.raises(SitemapError, match=r"several PointCloud2 topics \(/a/points, /b/points\): choose one with cloud_topic$") as several:
        open_survey(two)
    # the library names its parameter; `sitemap register` words it as its option
    assert several.value.naming({"cloud_topic": "--cloud-topic"}).problem.endswith("choose one with --cloud-topic")
    b = open_survey(two, cloud_topic="/b/points")
    assert b.gps_topic == "/fix" and len(b) == 3
    np.testing.assert_array_equal(next(b.sweeps()).points[0], [101, 102, 103])
    with pytest.raises(SitemapError, match=r"topic /c/points not in the bag \(topics: /a/points"):
        open_survey(two, cloud_topic="/c/points")
    with pytest.raises(SitemapError, match=r"topic /fix holds sensor_msgs/msg/NavSatFix, not PointCloud2"):
        open_survey(two, cloud_topic="/fix")


def test_bag_without_any_cloud(tmp_path: Path) -> None:
    ts = typestore("ros1")
    bag = custom_bag(tmp_path / "g.bag", "ros1", {"/fix": ("sensor_msgs/msg/NavSatFix", [fix_msg(ts, 1.0, 0, None)])})
    with pytest.raises(SitemapError, match=r"g.bag: no PointCloud2 topic in the bag \(topics: /fix \[sensor_msgs/msg/NavSatFix\]\)"):
        open_survey(bag)


def test_corrupt_message_skipped_and_bad_stamps(tmp_path: Path) -> None:
    ts = typestore()
    good = [simple_cloud(ts, 10.0 + 0.1 * i) for i in range(4)]
    good[2] = cloud_msg(ts, 10.2, b"\0" * 7, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12, 5)  # data too short
    good[3] = cloud_msg(ts, 10.3, b"", [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], 12, 0)  # empty cloud
    fixes = [fix_msg(ts, 10.0 + 0.2 * i, 0, (1, 1, 2)) for i in range(3)]
    bag = open_survey(custom_bag(tmp_path / "c", "ros2-sqlite3", {"/p": ("sensor_msgs/msg/PointCloud2", good), "/f": ("sensor_msgs/msg/NavSatFix", fixes)}))
    assert [s.index for s in bag.sweeps()] == [0, 1]
    reasons = dict(bag.skipped)
    assert "corrupt PointCloud2" in reasons[f"{tmp_path / 'c'}:/p#2"]
    assert reasons[f"{tmp_path / 'c'}:/p#3"] == "no valid points"

    # header stamps that go backwards (the bag's log times are in order)
    msgs = [simple_cloud(ts, t) for t in (10.0, 10.2, 10.1)]
    pc = ts.types["sensor_msgs/msg/PointCloud2"]
    from rosbags.rosbag2 import Writer

    with Writer(tmp_path / "d", version=9) as w:
        c = w.add_connection("/p", pc.__msgtype__, typestore=ts)
        f = w.add_connection("/f", "sensor_msgs/msg/NavSatFix", typestore=ts)
        for k, m in enumerate(msgs):
            w.write(c, 10**9 * (k + 1), ts.serialize_cdr(m, pc.__msgtype__))
        w.write(f, 10**9, ts.serialize_cdr(fixes[0], "sensor_msgs/msg/NavSatFix"))
    with pytest.raises(SitemapError, match=r"d: non-monotonic /p stamps"):
        open_survey(tmp_path / "d")


@pytest.mark.parametrize("kind", list(KINDS))
def test_truncated_bag(tmp_path: Path, survey_and_bags, kind: str) -> None:
    _, bags = survey_and_bags
    src = bags[kind]
    if kind == "ros1":
        dst = tmp_path / "cut.bag"
        data = src.read_bytes()
        dst.write_bytes(data[: len(data) // 2])
    else:
        dst = tmp_path / "cut"
        shutil.copytree(src, dst)
        (storage,) = [p for p in dst.iterdir() if p.suffix in (".db3", ".mcap")]
        data = storage.read_bytes()
        storage.write_bytes(data[: len(data) // 2])
    with pytest.raises(SitemapError, match=rf"{dst}: (cannot read bag|corrupt bag)") as err:
        open_survey(dst)
    assert "\n" not in str(err.value)


def test_garbage_bag_and_bad_yaml_beside(tmp_path: Path, survey_and_bags) -> None:
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 64)
    with pytest.raises(SitemapError, match="x.bag: cannot read bag"):
        open_survey(tmp_path / "x.bag")
    (tmp_path / "y.mcap").write_bytes(b"not mcap")
    with pytest.raises(SitemapError, match="y.mcap: cannot read bag"):
        open_survey(tmp_path / "y.mcap")
    _, bags = survey_and_bags
    shutil.copy(bags["ros1"], tmp_path / "z.bag")
    (tmp_path / "survey.yaml").write_text("lever_arm: 3\n")
    with pytest.raises(SitemapError, match=r"survey.yaml: invalid config value lever_arm"):
        open_survey(tmp_path / "z.bag")
    assert open_survey(tmp_path / "z.bag", config=SurveyConfig()).config == SurveyConfig()
