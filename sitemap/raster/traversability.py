"""Slope, step, roughness, object height and the traversable mask.

Window statistics are separable filters over the measured cells (SciPy
``correlate1d``/``minimum_filter``/``maximum_filter``). Slope and roughness come from a
least-squares plane fitted in each cell's window from the window's moment sums, taken
about each cell by correlating with the offsets (no centring arithmetic afterwards);
the mask's half of the sums is shared when the ground and the top surface are measured
at the same cells. No library offers a masked local plane fit, hence the closed form here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sitemap.machine import TraversabilityLimits


def window_cells(length_m: float, resolution_m: float) -> int:
    """Odd window size (cells) covering ``length_m``, at least 3."""
    return max(3, int(round(length_m / resolution_m)) | 1)


@dataclass(frozen=True)
class MaskMoments:
    """Sums over each cell's ``w`` x ``w`` window of the measured cells (1) and their
    offsets (du along columns, dv along rows) from the cell: the half of the plane fit
    that depends on the mask only, shared by slope and roughness when their masks agree."""

    w: int
    s1: np.ndarray
    su: np.ndarray
    sv: np.ndarray
    suu: np.ndarray
    svv: np.ndarray
    suv: np.ndarray


def _kernels(w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = np.arange(w, dtype=np.float64) - w // 2
    return np.ones(w), k, k * k


def _corr(a: np.ndarray, weights: np.ndarray, axis: int) -> np.ndarray:
    # correlate1d: out[i] = sum_k weights[k] a[i + k - w//2], zeros beyond the raster
    return ndimage.correlate1d(a, weights, axis=axis, mode="constant", cval=0.0)


def mask_moments(valid: np.ndarray, w: int) -> MaskMoments:
    """The window sums of the mask ``valid``, as separable correlations (9 one-dimensional
    passes; small integers, so exact): the moments centred on each cell directly."""
    one, k, k2 = _kernels(w)
    m = valid.astype(np.float64)
    m0, m1, m2 = _corr(m, one, 1), _corr(m, k, 1), _corr(m, k2, 1)
    return MaskMoments(w, _corr(m0, one, 0), _corr(m1, one, 0), _corr(m0, k, 0), _corr(m2, one, 0), _corr(m0, k2, 0), _corr(m1, k, 0))


def plane_fit(z: np.ndarray, w: int, moments: MaskMoments | None = None, residual: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Per cell: (gradient along columns, gradient along rows, residual RMS) of the
    least-squares plane through the measured cells of its ``w`` x ``w`` window.

    Gradients are in height units per cell. NaN where fewer than 4 cells are measured
    or the cells are collinear. ``moments``: :func:`mask_moments` of ``isfinite(z)``,
    if already computed; ``residual=False`` skips the RMS (None).
    """
    valid = np.isfinite(z)
    mm = moments if moments is not None else mask_moments(valid, w)
    one, k, _ = _kernels(w)
    offset = float(np.median(z[valid])) if valid.any() else 0.0  # heights near 0: well-conditioned sums
    zz = np.where(valid, z - offset, 0.0)
    z0, z1 = _corr(zz, one, 1), _corr(zz, k, 1)
    sz, svz, suz = _corr(z0, one, 0), _corr(z0, k, 0), _corr(z1, one, 0)
    s1, su, sv, suu, svv, suv = mm.s1, mm.su, mm.sv, mm.suu, mm.svv, mm.suv
    # Solve the symmetric 3x3 normal equations per cell by Cramer's rule (vectorised;
    # a batched np.linalg.solve is ~10x slower here).
    c00, c01, c02 = suu * svv - suv * suv, sv * suv - su * svv, su * suv - sv * suu
    det = s1 * c00 + su * c01 + sv * c02
    ok = (s1 > 3.5) & (np.abs(det) > 1e-9 * np.maximum(s1, 1.0) ** 3)
    rms = None
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = 1.0 / np.where(ok, det, 1.0)
        c11, c12 = s1 * svv - sv * sv, sv * su - s1 * suv
        c22 = s1 * suu - su * su
        gx = (c01 * sz + c11 * suz + c12 * svz) * inv
        gy = (c02 * sz + c12 * suz + c22 * svz) * inv
        if residual:
            a = (c00 * sz + c01 * suz + c02 * svz) * inv
            szz = _corr(_corr(zz * zz, one, 1), one, 0)
            rss = szz - (a * sz + gx * suz + gy * svz)
            rms = np.sqrt(np.maximum(rss, 0.0) / np.maximum(s1, 1.0))
            rms[~ok] = np.nan
    gx[~ok] = gy[~ok] = np.nan
    return gx, gy, rms


def slope_deg(ground: np.ndarray, w: int, cell_in_height_units: float, moments: MaskMoments | None = None) -> np.ndarray:
    gx, gy, _ = plane_fit(ground, w, moments, residual=False)
    s = np.degrees(np.arctan(np.hypot(gx, gy) / cell_in_height_units))
    return np.where(np.isfinite(ground), s, np.nan)


def roughness(elevation: np.ndarray, w: int, moments: MaskMoments | None = None) -> np.ndarray:
    _, _, rms = plane_fit(elevation, w, moments)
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
