"""Leaf helpers the scan and survey readers share: the raw cloud a reader returns,
per-point time fields, sweep cleaning and time checks. Imports no reader."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from sitemap.errors import SitemapError
from sitemap.types import Sweep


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
