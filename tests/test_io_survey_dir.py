"""Survey directories: sweep order and times, survey.yaml, skipping corrupt scans, streaming, bad input."""

from __future__ import annotations

import gc
import weakref
from pathlib import Path

import numpy as np
import pytest

from sitemap.errors import SitemapError
from sitemap.io import open_survey
from sitemap.io.survey import SurveyConfig, check_time_overlap

T0 = 1718000000.0
FORMATS = ("pcd-binary", "pcd-ascii", "pcd-compressed", "ply", "las", "laz", "bin")


def write_scan(path_stem: Path, fmt: str, xyz: np.ndarray, t: np.ndarray | None) -> Path:
    """Write one scan with an independent writer; returns the path (suffix from the format)."""
    if fmt.startswith("pcd"):
        from pypcd4 import Encoding, PointCloud

        path = path_stem.with_name(path_stem.name + ".pcd")
        cols = [xyz[:, 0], xyz[:, 1], xyz[:, 2]] + ([t.astype(np.float32)] if t is not None else [])
        names = ("x", "y", "z", "time")[: len(cols)]
        pc = PointCloud.from_points(cols, names, (np.float32,) * len(cols))
        if fmt == "pcd-compressed":
            import open3d as o3d

            tp = o3d.t.geometry.PointCloud()
            tp.point.positions = o3d.core.Tensor(xyz.astype(np.float32))
            if t is not None:
                tp.point.time = o3d.core.Tensor(t.astype(np.float32).reshape(-1, 1))
            o3d.t.io.write_point_cloud(str(path), tp, write_ascii=False, compressed=True)
        else:
            pc.save(path, encoding=Encoding.ASCII if fmt == "pcd-ascii" else Encoding.BINARY)
        return path
    if fmt == "ply":
        from plyfile import PlyData, PlyElement

        path = path_stem.with_name(path_stem.name + ".ply")
        dt = [("x", "f4"), ("y", "f4"), ("z", "f4")] + ([("time", "f4")] if t is not None else [])
        v = np.empty(len(xyz), dtype=dt)
        v["x"], v["y"], v["z"] = xyz.T
        if t is not None:
            v["time"] = t
        PlyData([PlyElement.describe(v, "vertex")], byte_order="<").write(str(path))
        return path
    if fmt in ("las", "laz"):
        import laspy

        path = path_stem.with_name(path_stem.name + "." + fmt)
        header = laspy.LasHeader(point_format=6, version="1.4")
        header.scales, header.offsets = [1 / 1024] * 3, [0.0] * 3  # exact for the 1/64 m grid
        if t is not None:
            header.add_extra_dim(laspy.ExtraBytesParams(name="time", type=np.float32))
        las = laspy.LasData(header)
        las.x, las.y, las.z = xyz.T
        if t is not None:
            las.time = t.astype(np.float32)
        las.write(path)
        return path
    assert fmt == "bin"
    path = path_stem.with_name(path_stem.name + ".bin")
    np.column_stack([xyz, np.ones(len(xyz))]).astype("<f4").tofile(path)
    return path


def write_survey_dir(
    root: Path,
    n: int = 7,
    formats: tuple[str, ...] = FORMATS,
    points: int = 300,
    stems_as_times: bool = True,
    seed: int = 0,
    yaml: str | None = "lever_arm: [0.1, -0.2, 0.5]\ntime_offset_s: 0.0\n",
) -> dict:
    """A small survey directory with known sweeps and fixes; returns the truth."""
    rng = np.random.default_rng(seed)
    scans = root / "scans"
    scans.mkdir(parents=True)
    times = T0 + 0.1 * np.arange(n) + rng.uniform(0, 0.01, n).round(3)
    truth = {"times": times, "points": [], "ptimes": []}
    for i in range(n):
        fmt = formats[i % len(formats)]
        xyz = rng.integers(-6400, 6400, size=(points, 3)) / 64.0  # exact in float32 and LAS at 1/1024 m
        t = None if fmt == "bin" else (np.arange(points) * (0.1 / points)).astype(np.float32).astype(np.float64)
        stem = f"{times[i]:.3f}" if stems_as_times else f"scan_{i}"
        write_scan(scans / stem, fmt, xyz, t)
        truth["points"].append(xyz)
        truth["ptimes"].append(t)
    if not stems_as_times:
        (root / "timestamps.txt").write_text("".join(f"{t:.3f}\n" for t in times))
    tg = T0 - 0.5 + 0.2 * np.arange(int(n * 0.5 + 6))
    tg = [float(x) for x in tg]
    lines = ["time,lat,lon,alt,std_east,std_north,std_up,fix"]
    for k, tk in enumerate(tg):
        if k == 3:  # an outage row
            lines.append(f"{tk},,,,,,,0")
        elif k == 5:  # float RTK
            lines.append(f"{tk},{47.3 + 1e-6 * k},{8.5 + 1e-6 * k},{450.0 + 0.01 * k},0.3,0.3,0.6,2")
        else:
            lines.append(f"{tk},{47.3 + 1e-6 * k},{8.5 + 1e-6 * k},{450.0 + 0.01 * k},0.02,0.02,0.04,4")
    (root / "gps.csv").write_text("\n".join(lines) + "\n")
    truth["gps_time"] = tg
    if yaml is not None:
        (root / "survey.yaml").write_text(yaml)
    return truth


def assert_matches_truth(survey, truth: dict, atol: float = 1e-5) -> None:
    np.testing.assert_allclose(survey.times(), truth["times"], atol=1e-6, rtol=0)
    sweeps = list(survey.sweeps())
    assert len(sweeps) == len(truth["times"])
    for i, s in enumerate(sweeps):
        assert s.index == i
        assert s.points.dtype == np.float64 and s.points.shape[1] == 3
        np.testing.assert_allclose(s.points, truth["points"][i], atol=atol, rtol=0)
        if truth["ptimes"][i] is None:
            assert s.times is None
        else:
            np.testing.assert_allclose(s.times, truth["ptimes"][i], atol=1e-7)


def test_all_formats_stems_as_times(tmp_path: Path) -> None:
    truth = write_survey_dir(tmp_path / "s")
    survey = open_survey(tmp_path / "s")
    assert len(survey) == 7
    assert_matches_truth(survey, truth)
    assert survey.skipped == []
    assert survey.config.lever_arm == (0.1, -0.2, 0.5)
    np.testing.assert_array_equal(survey.gps.time, truth["gps_time"])
    np.testing.assert_array_equal(survey.gps.fix[2:6], [4, 0, 4, 2])
    check_time_overlap(survey)


def test_timestamps_txt_and_natural_sort(tmp_path: Path) -> None:
    # 12 sweeps named scan_0..scan_11: a plain string sort would put scan_10 before scan_2
    truth = write_survey_dir(tmp_path / "s", n=12, stems_as_times=False, formats=("pcd-binary",))
    survey = open_survey(tmp_path / "s")
    assert [p.name for p in survey.files][:3] == ["scan_0.pcd", "scan_1.pcd", "scan_2.pcd"]
    assert survey.files[-1].name == "scan_11.pcd"
    assert_matches_truth(survey, truth)


def test_stem_times_sort_numerically(tmp_path: Path) -> None:
    scans = tmp_path / "scans"
    scans.mkdir()
    xyz = np.array([[1.0, 2.0, 3.0]])
    for stem in ("99.95", "100.0", "100.05", "9.5"):  # string order differs from numeric
        write_scan(scans / stem, "bin", xyz * float(stem), None)
    (tmp_path / "gps.csv").write_text("time,lat,lon,alt\n0,47,8,400\n200,47,8,400\n")
    survey = open_survey(tmp_path)
    np.testing.assert_array_equal(survey.times(), [9.5, 99.95, 100.0, 100.05])
    for s, t in zip(survey.sweeps(), survey.times(), strict=True):
        np.testing.assert_allclose(s.points[0], xyz[0] * t, rtol=1e-6)


def test_slicing_and_reiteration(tmp_path: Path) -> None:
    truth = write_survey_dir(tmp_path / "s", n=9, formats=("bin",))
    survey = open_survey(tmp_path / "s")
    assert [s.index for s in survey.sweeps(1, 8, 3)] == [1, 4, 7]
    assert [s.index for s in survey.sweeps(step=4)] == [0, 4, 8]
    assert [s.index for s in survey.sweeps(7)] == [7, 8]
    first = [s.points.sum() for s in survey.sweeps()]
    second = [s.points.sum() for s in survey.sweeps()]
    assert first == second == [p.sum() for p in truth["points"]]


def test_streaming_holds_one_sweep(tmp_path: Path) -> None:
    write_survey_dir(tmp_path / "s", n=8, formats=("pcd-binary",), points=20000)
    survey = open_survey(tmp_path / "s")
    refs = []
    for sweep in survey.sweeps():
        gc.collect()
        # every sweep yielded before this one is gone: the iterator keeps none of them
        assert all(r() is None for r in refs)
        refs.append(weakref.ref(sweep.points))
        del sweep
    assert len(refs) == 8


def test_corrupt_and_empty_scans_are_skipped(tmp_path: Path) -> None:
    truth = write_survey_dir(tmp_path / "s", n=6, formats=("pcd-binary", "ply", "bin"))
    files = sorted((tmp_path / "s" / "scans").iterdir(), key=lambda p: float(p.name[: -len(p.suffix)]))
    files[1].write_bytes(files[1].read_bytes()[:100])  # truncated PLY
    files[2].write_bytes(b"")  # empty KITTI file: zero points
    np.zeros((10, 4), "<f4").tofile(files[5])  # only (0, 0, 0) points: no returns
    survey = open_survey(tmp_path / "s")
    assert len(survey) == 6
    got = [s.index for s in survey.sweeps()]
    assert got == [0, 3, 4]
    reasons = dict(survey.skipped)
    assert set(reasons) == {str(files[1]), str(files[2]), str(files[5])}
    assert "corrupt PLY" in reasons[str(files[1])]
    assert reasons[str(files[2])] == "no valid points"
    list(survey.sweeps())  # reading again records nothing twice
    assert len(survey.skipped) == 3
    for s, i in zip(survey.sweeps(), got, strict=True):
        np.testing.assert_allclose(s.points, truth["points"][i], atol=1e-5)


def test_config_override_and_defaults(tmp_path: Path) -> None:
    write_survey_dir(tmp_path / "s", n=2, yaml=None)
    assert open_survey(tmp_path / "s").config == SurveyConfig()
    cfg = SurveyConfig(lever_arm=(1, 2, 3), time_offset_s=-0.25, min_range_m=2, max_range_m=80)
    assert open_survey(tmp_path / "s", config=cfg).config == cfg


def test_time_overlap(tmp_path: Path) -> None:
    write_survey_dir(tmp_path / "s", n=3, yaml="time_offset_s: 3600\n")
    survey = open_survey(tmp_path / "s")
    with pytest.raises(SitemapError, match=r"gps.csv: GPS times .* do not overlap sweep times"):
        check_time_overlap(survey)
    survey.config = SurveyConfig(time_offset_s=0.05)
    check_time_overlap(survey)


def test_no_fix_with_position_is_no_overlap(tmp_path: Path) -> None:
    write_survey_dir(tmp_path / "s", n=2, formats=("bin",))
    (tmp_path / "s" / "gps.csv").write_text(f"time,lat,lon,alt,fix\n{T0},,,,0\n")
    with pytest.raises(SitemapError, match="gps.csv: no GPS fix with a position"):
        check_time_overlap(open_survey(tmp_path / "s"))


# --- bad input: one-line SitemapError naming the file ---------------------------------


def one_line_error(path: Path, match: str, **kw) -> SitemapError:
    with pytest.raises(SitemapError, match=match) as err:
        open_survey(path, **kw)
    assert "\n" not in str(err.value)
    return err.value


@pytest.fixture
def survey_dir(tmp_path: Path) -> Path:
    write_survey_dir(tmp_path / "s", n=3, formats=("bin",))
    return tmp_path / "s"


def test_missing_survey_and_unknown_type(tmp_path: Path) -> None:
    one_line_error(tmp_path / "nope", r"nope: survey not found")
    (tmp_path / "survey.zip").write_bytes(b"PK")
    one_line_error(tmp_path / "survey.zip", r"survey.zip: unknown survey type")


def test_no_scans_folder(tmp_path: Path) -> None:
    (tmp_path / "gps.csv").write_text("time,lat,lon,alt\n1,47,8,400\n")
    one_line_error(tmp_path, rf"{tmp_path}: not a survey directory: no scans/")


def test_empty_scans_folder(tmp_path: Path) -> None:
    (tmp_path / "scans").mkdir()
    one_line_error(tmp_path, r"scans: no scan files")


def test_unknown_scan_types_named(survey_dir: Path) -> None:
    (survey_dir / "scans" / "notes.txt").write_text("hi")
    (survey_dir / "scans" / "photo.JPG").write_bytes(b"\xff")
    (survey_dir / "scans" / ".DS_Store").write_bytes(b"")  # hidden files are ignored
    err = one_line_error(survey_dir, r"scans: unknown scan file type\(s\): notes.txt, photo.JPG")
    assert ".pcd .ply .las .laz .bin" in str(err)


def test_duplicate_stem_times(survey_dir: Path) -> None:
    first = sorted((survey_dir / "scans").iterdir())[0]
    (survey_dir / "scans" / (first.stem + "0.bin")).write_bytes(first.read_bytes())  # 1.100 and 1.1000
    one_line_error(survey_dir, r"scans: duplicate sweep times")


def test_stems_without_times(survey_dir: Path) -> None:
    (survey_dir / "scans" / "frame_a.bin").write_bytes(b"\0" * 16)
    one_line_error(survey_dir, r"scans: no timestamps.txt and file stem 'frame_a' is not a time")


def test_timestamps_txt_problems(tmp_path: Path) -> None:
    write_survey_dir(tmp_path / "s", n=4, formats=("bin",), stems_as_times=False)
    stamps = tmp_path / "s" / "timestamps.txt"
    stamps.write_text("1.0\n2.0\n3.0\n")
    one_line_error(tmp_path / "s", r"timestamps.txt: 3 times for 4 scan files")
    stamps.write_text("1.0\n2.0\n1.5\n3.0\n")
    one_line_error(tmp_path / "s", r"timestamps.txt: non-monotonic sweep times")
    stamps.write_text("1.0\n2.0\n2.0\n3.0\n")
    one_line_error(tmp_path / "s", r"timestamps.txt: duplicate sweep times")
    stamps.write_text("1.0\n2.0\nlater\n3.0\n")
    one_line_error(tmp_path / "s", r"timestamps.txt: line 3: 'later' is not a time")


def test_missing_or_empty_gps_csv(survey_dir: Path) -> None:
    (survey_dir / "gps.csv").write_text("")
    one_line_error(survey_dir, r"gps.csv: empty GPS file")
    (survey_dir / "gps.csv").unlink()
    one_line_error(survey_dir, r"gps.csv: GPS file not found")


@pytest.mark.parametrize(
    "text, match",
    [
        ("lever_arm: [1, 2\n", "invalid YAML"),
        ("lever_arm: [1, 2]\n", "lever_arm"),
        ("lever_arm: [1, 2, x]\n", "lever_arm"),
        ("time_offset: 0.1\n", "time_offset"),  # a typo, not silently ignored
        ("min_range_m: 5\nmax_range_m: 2\n", "max_range_m must be greater"),
        ("min_range_m: -1\n", "min_range_m"),
        ("- 1\n- 2\n", "mapping"),
    ],
)
def test_invalid_survey_yaml(survey_dir: Path, text: str, match: str) -> None:
    (survey_dir / "survey.yaml").write_text(text)
    err = one_line_error(survey_dir, match)
    assert str(err).startswith(str(survey_dir / "survey.yaml"))


def test_topics_only_for_bags(survey_dir: Path) -> None:
    one_line_error(survey_dir, "topics can only be chosen for a bag", cloud_topic="/points")
