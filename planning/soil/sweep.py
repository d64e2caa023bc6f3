"""The scoop's cut: soil above the bucket edge's swept path (paper §III-C, eq. 4).

A scoop is a straight drag of the cutting edge (width ``w``) from its entry point
along a heading on the ground. At along-track distance ``u`` from the entry the
edge is ``depth(u) = min(u tan(gamma_min), h_max, h - target)`` under the local
surface: the penetration wedge along the bucket axis, then the drag at the
penetration depth ``h_max``, never below the design surface. The scooped volume is
eq. 4's integral of that depth over the swept area; the drag stops where it reaches
``v_max`` (the bucket is full) or at its length (the stop radius).

The swept area is rasterised with linear edge ramps one cell wide (a cell half
inside the rectangle counts half), so the volume is a continuous function of the
entry point - the digging planner's Gaussian process needs that - and a cell
partly swept is lowered by the swept fraction of its depth, so the soil removed
equals the volume reported, exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sweep:
    """A drag of the cutting edge in the site CRS.

    ``x0, y0``: where the edge enters the ground; ``heading``: drag direction
    (rad, CCW from +x; radially inward for a scoop); ``length``: longest drag (m,
    to the stop radius); ``tan_pen``: tan of the penetration angle (``inf`` for a
    grading sweep that starts at full depth).
    """

    x0: float
    y0: float
    heading: float
    length: float
    width: float
    h_max: float
    v_max: float
    tan_pen: float = math.tan(0.5)


def sweep_cut(
    px: np.ndarray,
    py: np.ndarray,
    avail: np.ndarray,
    sweep: Sweep,
    resolution: float,
) -> tuple[np.ndarray, float, float]:
    """Depth removed per cell, the scooped volume (m3) and the drag length reached (m).

    ``px, py``: cell-centre coordinates (same frame as ``sweep.x0, y0``);
    ``avail``: soil above the target per cell (0 where nothing may be dug).
    """
    cut, u, vol_bins, du = _cut_and_bins(px, py, avail, sweep.x0, sweep.y0, sweep.heading, sweep.length, sweep.width, sweep.h_max, sweep.tan_pen, resolution)
    area = resolution * resolution
    total = float(vol_bins.sum())
    if total <= sweep.v_max:
        return cut, total, float(sweep.length)
    # Bucket full inside bin k: cells of earlier bins are cut entirely, bin k by the fraction
    # that tops the bucket up to v_max, later ones not at all.
    cum = np.cumsum(vol_bins)
    k = int(np.searchsorted(cum, sweep.v_max))
    before = float(cum[k - 1]) if k > 0 else 0.0
    frac = (sweep.v_max - before) / float(vol_bins[k])
    b = _bin_index(u, du, len(vol_bins))
    scale = np.where(b < k, 1.0, np.where(b == k, frac, 0.0))
    cut = cut * scale
    return cut, float(cut.sum() * area), float(min(sweep.length, (k + frac) * du))


def sweep_volume(px, py, avail, x0, y0, heading, length, width, h_max, tan_pen, v_max, resolution) -> float:
    """Scooped volume only (the digging planner's objective, eq. 7): same model as :func:`sweep_cut`."""
    _, _, vol_bins, _ = _cut_and_bins(px, py, avail, x0, y0, heading, length, width, h_max, tan_pen, resolution)
    return float(min(vol_bins.sum(), v_max))


def _bin_index(u: np.ndarray, du: float, n: int) -> np.ndarray:
    return np.clip((u / du).astype(np.int64), 0, n - 1)


def _cut_and_bins(px, py, avail, x0, y0, heading, length, width, h_max, tan_pen, resolution):
    c, s = math.cos(heading), math.sin(heading)
    dx = px - x0
    dy = py - y0
    u = dx * c + dy * s  # along the drag
    v = dy * c - dx * s  # across, along the cutting edge
    inv = 1.0 / resolution
    # Coverage ramps: 1 inside, 0 one half-cell outside the edge (see the module docstring).
    w = np.clip(0.5 + (0.5 * width - np.abs(v)) * inv, 0.0, 1.0)
    w *= np.clip(0.5 + (length - u) * inv, 0.0, 1.0)
    pen = np.maximum(u, 0.0) * tan_pen if math.isfinite(tan_pen) else np.where(u >= 0, h_max, 0.0)
    depth = np.minimum(np.minimum(pen, h_max), avail)
    cut = w * depth
    du = 0.5 * resolution
    n = math.ceil(length / du) + 2
    vol_bins = np.bincount(_bin_index(u, du, n).ravel(), weights=cut.ravel(), minlength=n) * (resolution * resolution)
    return cut, u, vol_bins, du
