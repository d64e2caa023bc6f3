"""Survey input: one API over a survey directory and ROS 1 / ROS 2 bags.

``open_survey(path)`` returns a :class:`Survey` that lists its sweeps cheaply,
holds all GPS fixes, and streams sweeps one at a time in time order (it can be
iterated again: registration reads twice). The formats are described in
``docs/survey_input.md``.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sitemap.errors import SitemapError
from sitemap.types import GpsFixes, Sweep


class SurveyConfig(BaseModel):
    """Per-survey settings (``survey.yaml``)."""

    model_config = ConfigDict(extra="forbid")

    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """GPS antenna position in the LiDAR frame (m)."""
    time_offset_s: float = 0.0
    """LiDAR clock minus GPS clock: ``t_lidar = t_gps + time_offset_s``."""
    min_range_m: float = Field(1.0, ge=0.0)
    max_range_m: float = Field(120.0, gt=0.0)

    @field_validator("lever_arm", "time_offset_s")
    @classmethod
    def _finite(cls, v):  # noqa: ANN001, ANN206 - pydantic hook
        if not np.all(np.isfinite(np.asarray(v, dtype=np.float64))):
            raise ValueError("must be finite")
        return v

    @model_validator(mode="after")
    def _ranges(self) -> SurveyConfig:
        if self.max_range_m <= self.min_range_m:
            raise ValueError("max_range_m must be greater than min_range_m")
        return self


class RawCloud(NamedTuple):
    """What a scan-file reader returns: coordinates and the raw per-point time column, if any."""

    xyz: np.ndarray  # N x 3 float64, sensor frame, not yet cleaned
    time: np.ndarray | None = None  # raw values of the time field, native dtype
    time_field: str | None = None  # its name (see TIME_FIELDS)
    intensity: np.ndarray | None = None  # raw return strengths, native dtype (see las_intensity)


# Return-strength field names we recognise, in order of preference.
INTENSITY_FIELDS: tuple[str, ...] = ("intensity", "reflectivity")


def pick_intensity_field(names: list[str] | tuple[str, ...]) -> str | None:
    """The return-strength field among ``names`` (first of INTENSITY_FIELDS), or None."""
    return next((n for n in INTENSITY_FIELDS if n in names), None)


def las_intensity(values: np.ndarray) -> np.ndarray:
    """Return strengths on LAS's unsigned 16-bit scale (float32, 0..65535): integers are
    kept (clipped), floats that are all within [0, 1] are normalised strengths and scaled
    by 65535 (PCD/PLY/KITTI writers commonly store them so), other floats are clipped."""
    v = np.asarray(values).reshape(-1)
    if v.dtype.kind == "f":
        v = v.astype(np.float64)
        finite = v[np.isfinite(v)]
        if finite.size and finite.min() >= 0.0 and finite.max() <= 1.0:
            v = v * 65535.0
    return np.clip(np.nan_to_num(v.astype(np.float64), nan=0.0), 0.0, 65535.0).astype(np.float32)


# Per-point time field names we recognise, in order of preference.
TIME_FIELDS: tuple[str, ...] = ("time", "t", "timestamp", "offset_time")

# A relative per-point time never exceeds a few seconds; anything beyond this is
# an absolute time stamp (epoch seconds) and is made relative to the sweep time.
_ABSOLUTE_TIME_S = 1.0e5


def pick_time_field(names: list[str] | tuple[str, ...]) -> str | None:
    """The per-point time field among ``names`` (case-sensitive, first of TIME_FIELDS)."""
    for name in TIME_FIELDS:
        if name in names:
            return name
    return None


def point_times_s(values: np.ndarray, sweep_time: float) -> np.ndarray:
    """Per-point times in seconds after ``sweep_time`` (float64).

    Integer-typed fields are nanoseconds (Ouster ``t``, Livox ``offset_time``),
    float fields seconds (Velodyne/Hesai ``time``/``timestamp``). Absolute stamps
    (beyond 1e5 s) are made relative to the sweep time.
    """
    values = np.asarray(values)
    if np.issubdtype(values.dtype, np.integer):
        t = values.astype(np.float64) * 1e-9
    else:
        t = values.astype(np.float64)
    finite = t[np.isfinite(t)]
    if finite.size and np.median(np.abs(finite)) > _ABSOLUTE_TIME_S:
        t = t - sweep_time
    return t


def make_sweep(raw: RawCloud, sweep_time: float, source: str, index: int) -> Sweep:
    """A cleaned :class:`Sweep`: non-finite and all-zero points (no return) removed.

    Range limits are not applied here: registration does that with the config.
    """
    xyz = np.asarray(raw.xyz, dtype=np.float64).reshape(-1, 3)
    keep = np.isfinite(xyz).all(axis=1) & (xyz != 0.0).any(axis=1)
    times = None
    if raw.time is not None:
        t = point_times_s(np.asarray(raw.time).reshape(-1), sweep_time)
        keep &= np.isfinite(t)
        times = t[keep]
    intensity = None
    if raw.intensity is not None and np.asarray(raw.intensity).size == xyz.shape[0]:
        intensity = las_intensity(raw.intensity)[keep]
    return Sweep(time=float(sweep_time), points=np.ascontiguousarray(xyz[keep]), times=times, source=source, index=index, intensity=intensity)


def check_strictly_increasing(times: np.ndarray, what: str, path: Path | str) -> None:
    """SitemapError naming ``path`` unless ``times`` are finite and strictly increasing."""
    times = np.asarray(times, dtype=np.float64)
    if not np.all(np.isfinite(times)):
        bad = int(np.flatnonzero(~np.isfinite(times))[0])
        raise SitemapError(f"{what} {bad + 1} is not a finite time", path)
    d = np.diff(times)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        kind = "duplicate" if d[i] == 0 else "non-monotonic"
        raise SitemapError(f"{kind} {what}s: {what} {i + 2} ({times[i + 1]:.6f}) after {times[i]:.6f}", path)


class Survey(abc.ABC):
    """A survey: sweeps (LiDAR clock, sensor frame) plus GPS fixes (GPS clock)."""

    source: Path
    config: SurveyConfig
    gps: GpsFixes
    skipped: list[tuple[str, str]]

    @abc.abstractmethod
    def __len__(self) -> int:
        """Number of sweeps (cheap: a listing or a message count)."""

    @abc.abstractmethod
    def times(self) -> np.ndarray:
        """Sweep times (LiDAR clock), strictly increasing."""

    @abc.abstractmethod
    def _read(self, indices: range) -> Iterator[Sweep]:
        """Yield the sweeps at ``indices`` (increasing), skipping unreadable ones."""

    def sweeps(self, start: int = 0, stop: int | None = None, step: int = 1) -> Iterator[Sweep]:
        """Stream sweeps ``[start:stop:step]`` in time order, one in memory at a time.

        A corrupt or empty sweep is not yielded; it is appended to ``skipped``
        as ``(source, reason)`` (once per survey, however often it is read).
        """
        if step < 1:
            raise ValueError("step must be >= 1")
        return self._read(range(len(self))[start:stop:step])

    def _skip(self, source: str, reason: str) -> None:
        entry = (source, " ".join(reason.split()))
        if entry not in self.skipped:
            self.skipped.append(entry)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.source)!r}, sweeps={len(self)}, fixes={len(self.gps)})"


def load_survey_config(path: Path) -> SurveyConfig:
    """``survey.yaml`` as a SurveyConfig (defaults where absent); SitemapError naming it if invalid."""
    from sitemap.config import load_model

    if not path.is_file():
        return SurveyConfig()
    return load_model(SurveyConfig, path)


def open_survey(
    path: str | Path,
    cloud_topic: str | None = None,
    gps_topic: str | None = None,
    config: SurveyConfig | None = None,
) -> Survey:
    """Open a survey directory, a ROS 1 ``.bag``, or a ROS 2 bag (directory, ``.db3``, ``.mcap``).

    ``config`` replaces the survey's own ``survey.yaml``. Topics are found by
    message type unless named.
    """
    path = Path(path)
    if not path.exists():
        raise SitemapError("survey not found", path)
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        from sitemap.io.survey_dir import SurveyDir

        if cloud_topic or gps_topic:
            raise SitemapError("topics can only be chosen for a bag, not a survey directory", path)
        return SurveyDir(path, config=config)
    if path.is_dir() or path.suffix.lower() in (".bag", ".db3", ".mcap"):
        from sitemap.io.rosbag import RosBagSurvey

        return RosBagSurvey(path, cloud_topic=cloud_topic, gps_topic=gps_topic, config=config)
    raise SitemapError(
        "unknown survey type: expected a survey directory (scans/, gps.csv), "
        "a ROS 1 .bag, or a ROS 2 bag (directory, .db3 or .mcap)",
        path,
    )


def check_time_overlap(survey: Survey) -> None:
    """SitemapError naming the GPS source unless GPS (+ offset) and sweep times overlap."""
    gps = survey.gps
    where = gps.source or survey.source
    valid = gps.valid()
    if not np.any(valid):
        raise SitemapError("no GPS fix with a position (all rows are outages)", where)
    t_gps = gps.time[valid] + survey.config.time_offset_s
    t_sweep = survey.times()
    if len(t_sweep) == 0:
        raise SitemapError("no sweeps", survey.source)
    lo, hi = max(t_gps[0], t_sweep[0]), min(t_gps[-1], t_sweep[-1])
    if lo > hi:
        raise SitemapError(
            f"GPS times {t_gps[0]:.3f}..{t_gps[-1]:.3f} (with time_offset_s {survey.config.time_offset_s:g}) "
            f"do not overlap sweep times {t_sweep[0]:.3f}..{t_sweep[-1]:.3f}",
            where,
        )
