"""GPS fixes as graph measurements: local frame, time alignment, noise, lever arm.

* The local ENU frame is anchored at the first good fix (the first fixed-RTK fix,
  else the first usable one); all conversions go through pyproj (sitemap.georef).
* Fix times move to the LiDAR clock: ``t_lidar = t_gps + time_offset_s``.
* Noise: the receiver's per-axis std, replaced by a quality default where missing
  and floored by quality (single >> float >> fixed), so a zero std never makes the
  graph singular and a float fix never claims centimetres.
* GPS is interpolated (linearly, between the two fixes bracketing it, no further
  apart than ``max_gap_s``) to each keyframe time, so a GPS factor never depends on
  the odometry: a failed ICP step stays one bad odometry factor for the robust loss.
* Outliers are classified per fix: the optimised trajectory, interpolated to the
  fix time, is compared with the fix (whitened by its std); a fix above the
  threshold is left out of the interpolation and the graph is solved again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitemap.georef import LocalFrame
from sitemap.registration import se3
from sitemap.registration.config import GpsConfig
from sitemap.types import GpsFixes, Trajectory

FIXED, FLOAT, SINGLE = 4, 2, 1


def anchor_frame(gps: GpsFixes) -> LocalFrame:
    """ENU frame at the first fixed-RTK fix, else the first usable fix."""
    valid = gps.valid()
    best = valid & (gps.fix == FIXED)
    idx = np.flatnonzero(best if best.any() else valid)
    if idx.size == 0:
        raise ValueError("no usable GPS fix")
    i = int(idx[0])
    return LocalFrame.at(float(gps.lat[i]), float(gps.lon[i]), float(gps.h[i]))


def fix_sigmas(std: np.ndarray, fix: np.ndarray, cfg: GpsConfig) -> np.ndarray:
    """Per-axis std (E, N, U) the graph uses for each fix."""
    std = np.array(std, dtype=np.float64).reshape(-1, 3)
    fix = np.asarray(fix)
    default = np.where(
        (fix == FIXED)[:, None],
        np.array(cfg.default_std_fixed),
        np.where((fix == FLOAT)[:, None], np.array(cfg.default_std_float), np.array(cfg.default_std_single)),
    )
    floor = np.where(fix == FIXED, cfg.floor_fixed_m, np.where(fix == FLOAT, cfg.floor_float_m, cfg.floor_single_m))
    std = np.where(np.isfinite(std) & (std > 0.0), std, default)
    return np.maximum(std, floor[:, None])


@dataclass
class GpsMeasurements:
    """Usable fixes in the local frame, on the LiDAR clock."""

    rows: np.ndarray
    """Row of each fix in the survey's GpsFixes (0-based, gps.csv data rows)."""
    time: np.ndarray
    enu: np.ndarray
    sigma: np.ndarray
    fix: np.ndarray

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def subset(self, mask: np.ndarray) -> GpsMeasurements:
        return GpsMeasurements(self.rows[mask], self.time[mask], self.enu[mask], self.sigma[mask], self.fix[mask])


def measurements(gps: GpsFixes, frame: LocalFrame, time_offset_s: float, cfg: GpsConfig) -> GpsMeasurements:
    valid = gps.valid()
    if not cfg.use_single:
        valid &= gps.fix != SINGLE
    rows = np.flatnonzero(valid)
    enu = frame.lla_to_enu(gps.lat[rows], gps.lon[rows], gps.h[rows])
    return GpsMeasurements(
        rows=rows,
        time=np.asarray(gps.time[rows], dtype=np.float64) + float(time_offset_s),
        enu=enu,
        sigma=fix_sigmas(gps.std[rows], gps.fix[rows], cfg),
        fix=np.asarray(gps.fix[rows]),
    )


def spikes(meas: GpsMeasurements, threshold_m: float = 0.5) -> np.ndarray:
    """Fixes that jump away from the line through their two neighbours (single-epoch multipath).

    A quick screen for the odometry's GPS seeding only; the graph classifies outliers
    properly. The neighbours' time-weighted mean predicts a fix to millimetres at
    5-10 Hz on a smooth path.
    """
    out = np.zeros(len(meas), bool)
    if len(meas) < 3:
        return out
    t, e = meas.time, meas.enu
    f = ((t[1:-1] - t[:-2]) / np.maximum(t[2:] - t[:-2], 1e-9))[:, None]
    pred = (1.0 - f) * e[:-2] + f * e[2:]
    dev = np.linalg.norm(e[1:-1] - pred, axis=1)
    tol = threshold_m + 3.0 * np.linalg.norm(meas.sigma[1:-1], axis=1)
    out[1:-1] = dev > tol
    # A spike also makes its neighbours look bad; keep them unless they stand out on their own.
    out[1:-1] &= dev >= np.maximum(np.r_[0.0, dev[:-1]], np.r_[dev[1:], 0.0])
    return out


def outages(times: np.ndarray, t_start: float, t_end: float, min_gap_s: float) -> list[tuple[float, float]]:
    """Spans inside [t_start, t_end] longer than ``min_gap_s`` without a usable fix."""
    t = np.sort(times[(times >= t_start) & (times <= t_end)])
    edges = np.concatenate([[t_start], t, [t_end]])
    gaps = np.diff(edges)
    return [(float(edges[i]), float(edges[i + 1])) for i in np.flatnonzero(gaps > min_gap_s)]


@dataclass
class GpsAttachment:
    """GPS interpolated to one keyframe: factor ``X_k.t + X_k.R @ lever_arm = enu``."""

    keyframe: int
    enu: np.ndarray
    sigma: np.ndarray
    fixes: tuple[int, int]
    """The two bracketing fixes (indices into GpsMeasurements)."""


def interpolate(meas: GpsMeasurements, active: np.ndarray, times: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """GPS at ``times`` between the two active fixes around each: (enu, sigma, ok, bracketing fix indices)."""
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    n = times.size
    enu, sigma = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    ok = np.zeros(n, bool)
    pairs = np.full((n, 2), -1, dtype=np.int64)
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return enu, sigma, ok, pairs
    t = meas.time[idx]
    jb = np.searchsorted(t, times, side="right")
    on_last = (jb == idx.size) & (t[-1] == times)  # exactly on the last fix
    jb = np.where(on_last, idx.size - 1, jb)
    ok = (jb > 0) & (jb < idx.size)
    a = idx[np.clip(jb - 1, 0, idx.size - 1)]
    b = idx[np.clip(jb, 0, idx.size - 1)]
    a = np.where(on_last, b, a)
    gap = meas.time[b] - meas.time[a]
    ok &= (gap <= max_gap_s) | ((jb > 0) & (meas.time[a] == times))  # on a fix: no gap to bridge
    f = np.where(gap > 0, (times - meas.time[a]) / np.where(gap > 0, gap, 1.0), 0.0)[:, None]
    enu = np.where(ok[:, None], (1.0 - f) * meas.enu[a] + f * meas.enu[b], np.nan)
    # Errors of successive fixes are strongly correlated: blend the stds, do not shrink them.
    sigma = np.where(ok[:, None], (1.0 - f) * meas.sigma[a] + f * meas.sigma[b], np.nan)
    pairs = np.where(ok[:, None], np.column_stack([a, b]), -1)
    return enu, sigma, ok, pairs


def to_keyframes(meas: GpsMeasurements, active: np.ndarray, kf_times: np.ndarray, max_gap_s: float) -> list[GpsAttachment]:
    """GPS at each keyframe time from the active fixes around it (none in an outage)."""
    enu, sigma, ok, pairs = interpolate(meas, active, kf_times, max_gap_s)
    return [GpsAttachment(int(k), enu[k], sigma[k], (int(pairs[k, 0]), int(pairs[k, 1]))) for k in np.flatnonzero(ok)]


def fix_residuals(meas: GpsMeasurements, sweep_times: np.ndarray, sweep_poses: np.ndarray, lever_arm: np.ndarray) -> np.ndarray:
    """Antenna of the trajectory at each fix time minus the fix (E, N, U); NaN outside the sweeps' span."""
    res = np.full((len(meas), 3), np.nan)
    inside = (meas.time >= sweep_times[0]) & (meas.time <= sweep_times[-1])
    if inside.any():
        T = Trajectory(sweep_times, sweep_poses, frame="ENU").interpolate(meas.time[inside])
        ant = np.einsum("nij,j->ni", T[:, :3, :3], np.asarray(lever_arm, dtype=np.float64)) + T[:, :3, 3]
        res[inside] = ant - meas.enu[inside]
    return res


def align(odo_antenna: np.ndarray, enu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Rigid transform (4x4) from the odometry frame to ENU fitting antenna tracks.

    Weighted Kabsch (Umeyama without scale), then refit on the inliers (residual
    below 3x the median + 0.5 m) so multipath outliers do not tilt the start.
    If the track is too straight to fix the roll about it, fall back to yaw only
    (assumes the odometry frame's z is up, as for a level-mounted LiDAR).
    """
    w = 1.0 / np.maximum(sigma.mean(axis=1), 1e-3) ** 2
    keep = np.ones(len(enu), bool)
    T = np.eye(4)
    for _ in range(3):
        T = _kabsch(odo_antenna[keep], enu[keep], w[keep])
        r = np.linalg.norm(se3.apply(T, odo_antenna) - enu, axis=1)
        keep = r <= 3.0 * np.median(r) + 0.5
        if keep.sum() < 3:
            keep = np.ones(len(enu), bool)
            break
    return T


def fixes_roll(odo_antenna: np.ndarray, sigma: np.ndarray) -> bool:
    """Whether the antenna track bends enough for GPS to fix the roll about it (``align``'s test)."""
    w = 1.0 / np.maximum(sigma.mean(axis=1), 1e-3) ** 2
    w = w / w.sum()
    A = odo_antenna - w @ odo_antenna
    sv = np.linalg.svd(A * np.sqrt(w)[:, None], compute_uv=False)
    return bool(sv.size >= 2 and sv[1] >= _BEND_M)


_BEND_M = 0.3
"""Weighted spread (m) of the track off its line below which the roll about it is not fixed."""


def _kabsch(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    A, B = src - cs, dst - cd
    sv = np.linalg.svd(A * np.sqrt(w)[:, None], compute_uv=False)
    T = np.eye(4)
    if sv.size >= 2 and sv[1] >= _BEND_M:
        T[:3, :3] = Rotation.align_vectors(B, A, weights=w)[0].as_matrix()
    elif sv.size and sv[0] >= _BEND_M:
        # A straight track fixes the heading only: the 2-D rotation angle in closed form.
        yaw = np.arctan2(w @ (A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]), w @ (A[:, 0] * B[:, 0] + A[:, 1] * B[:, 1]))
        T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    T[:3, 3] = cd - T[:3, :3] @ cs
    return T
