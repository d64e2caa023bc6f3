"""Slope, step, roughness, object height and the traversable mask.

All window statistics are box filters over the measured cells (SciPy
``uniform_filter``/``minimum_filter``/``maximum_filter``), so each costs a few
passes over the raster whatever the window size. Slope and roughness come from a
least-squares plane fitted in each cell's window from the window's moment sums;
no library offers a masked local plane fit, hence the closed form here.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from sitemap.machine import TraversabilityLimits


def window_cells(length_m: float, resolution_m: float) -> int:
    """Odd window size (cells) covering ``length_m``, at least 3."""
    return max(3, int(round(length_m / resolution_m)) | 1)


def _box_sum(a: np.ndarray, w: int) -> np.ndarray:
    return ndimage.uniform_filter(a, size=w, mode="constant", cval=0.0) * float(w * w)


def plane_fit(z: np.ndarray, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per cell: (gradient along columns, gradient along rows, residual RMS) of the
    least-squares plane through the measured cells of its ``w`` x ``w`` window.

    Gradients are in height units per cell. NaN where fewer than 4 cells are measured
    or the cells are collinear.
    """
    m = np.isfinite(z).astype(np.float64)
    offset = float(np.nanmedian(z)) if m.any() else 0.0
    zz = np.where(m > 0, z - offset, 0.0)
    rows, cols = z.shape
    X = np.broadcast_to(np.arange(cols, dtype=np.float64), z.shape)
    Y = np.broadcast_to(np.arange(rows, dtype=np.float64)[:, None], z.shape)
    s1 = _box_sum(m, w)
    sx, sy = _box_sum(m * X, w), _box_sum(m * Y, w)
    sxx, syy, sxy = _box_sum(m * X * X, w), _box_sum(m * Y * Y, w), _box_sum(m * X * Y, w)
    sz, sxz, syz, szz = _box_sum(zz, w), _box_sum(zz * X, w), _box_sum(zz * Y, w), _box_sum(zz * zz, w)
    # Centre the moments on each cell so the normal equations are well conditioned.
    su, sv = sx - X * s1, sy - Y * s1
    suu = sxx - 2 * X * sx + X * X * s1
    svv = syy - 2 * Y * sy + Y * Y * s1
    suv = sxy - X * sy - Y * sx + X * Y * s1
    suz, svz = sxz - X * sz, syz - Y * sz
    # Solve the symmetric 3x3 normal equations per cell by Cramer's rule (vectorised;
    # a batched np.linalg.solve is ~10x slower here).
    c00, c01, c02 = suu * svv - suv * suv, sv * suv - su * svv, su * suv - sv * suu
    det = s1 * c00 + su * c01 + sv * c02
    ok = (s1 > 3.5) & (np.abs(det) > 1e-9 * np.maximum(s1, 1.0) ** 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = 1.0 / np.where(ok, det, 1.0)
        c11, c12 = s1 * svv - sv * sv, sv * su - s1 * suv
        c22 = s1 * suu - su * su
        a = (c00 * sz + c01 * suz + c02 * svz) * inv
        gx = (c01 * sz + c11 * suz + c12 * svz) * inv
        gy = (c02 * sz + c12 * suz + c22 * svz) * inv
        rss = szz - (a * sz + gx * suz + gy * svz)
        rms = np.sqrt(np.maximum(rss, 0.0) / np.maximum(s1, 1.0))
    gx[~ok] = gy[~ok] = rms[~ok] = np.nan
    return gx, gy, rms


def slope_deg(ground: np.ndarray, w: int, cell_in_height_units: float) -> np.ndarray:
    gx, gy, _ = plane_fit(ground, w)
    s = np.degrees(np.arctan(np.hypot(gx, gy) / cell_in_height_units))
    return np.where(np.isfinite(ground), s, np.nan)


def roughness(elevation: np.ndarray, w: int) -> np.ndarray:
    _, _, rms = plane_fit(elevation, w)
    return np.where(np.isfinite(elevation), rms, np.nan)


def step(elevation: np.ndarray, w: int) -> np.ndarray:
    """Largest height difference among the measured cells of each cell's window."""
    valid = np.isfinite(elevation)
    hi = ndimage.maximum_filter(np.where(valid, elevation, -np.inf), size=w, mode="nearest")
    lo = ndimage.minimum_filter(np.where(valid, elevation, np.inf), size=w, mode="nearest")
    return np.where(valid, hi - lo, np.nan)


def traversable(slope: np.ndarray, step_: np.ndarray, rough: np.ndarray, hag: np.ndarray, limits: TraversabilityLimits, unit_m: float = 1.0) -> np.ndarray:
    """1 where every limit holds, 0 elsewhere (unknown cells are not traversable)."""
    with np.errstate(invalid="ignore"):
        ok = (
            (slope <= limits.max_slope_deg)
            & (step_ <= limits.max_step / unit_m)
            & (rough <= limits.max_roughness / unit_m)
            & (hag <= limits.max_object_height / unit_m)
        )
    return ok.astype(np.float32)
