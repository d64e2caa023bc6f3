"""The dump's deposit (paper §III-C, eq. 5) and the angle-of-repose relaxation.

Eq. 5: the bucket's volume ``V`` lands as the sum of ``N`` bucket-slice Gaussians,
slice ``i`` centred at its position along the cutting edge with covariance
``Sigma = R(psi) diag(s_along^2, s_across^2) R(psi)^T`` rotated by the bucket
heading ``psi``; each carries ``V / N``. On the grid each slice's density is
evaluated at the cell centres and normalised over the known cells it touches, so
the deposit sums to ``V`` to rounding (a slice running off the map or onto cells
without elevation puts its share on the known ones).

The relaxation (beyond the paper) moves loose soil downhill wherever a step
between 4-neighbours is steeper than the angle of repose, until none is steeper by
more than a tolerance. Fluxes are exchanged pairwise, so it conserves volume
exactly; only loose (dumped) soil moves, so cut walls stand.
"""

from __future__ import annotations

import math

import numpy as np


def gaussian_deposit(
    px: np.ndarray,
    py: np.ndarray,
    known: np.ndarray,
    x: float,
    y: float,
    heading: float,
    volume: float,
    width: float,
    n_slices: int,
    sigma_along: float,
    sigma_across: float,
    cell_area: float,
) -> np.ndarray:
    """Height added per cell (m) by eq. 5; sums to ``volume / cell_area`` over ``known`` cells.

    Raises ``ValueError`` if a slice touches no known cell.
    """
    c, s = math.cos(heading), math.sin(heading)
    out = np.zeros(px.shape)
    # Slice centres spread along the cutting edge (perpendicular to the heading).
    offs = (np.arange(n_slices) + 0.5) / n_slices * width - 0.5 * width
    for o in offs:
        dx = px - (x - s * o)
        dy = py - (y + c * o)
        a = dx * c + dy * s
        b = dy * c - dx * s
        # exp of the rotated quadratic form; the 1/(2 pi |Sigma|^1/2) factor cancels in the normalisation
        g = np.exp(-0.5 * ((a / sigma_along) ** 2 + (b / sigma_across) ** 2))
        g = np.where(known, g, 0.0)
        tot = g.sum()
        if not tot > 0:
            raise ValueError("dump slice falls on no cell with elevation")
        out += g * (volume / n_slices / (tot * cell_area))
    return out


def relax_repose(
    h: np.ndarray,
    loose: np.ndarray,
    resolution: float,
    repose_deg: float,
    tolerance: float,
    max_iter: int,
) -> float:
    """Relax ``h`` (and ``loose``) in place; returns the volume moved (m3)."""
    limit = resolution * math.tan(math.radians(repose_deg))
    area = resolution * resolution
    moved = 0.0
    # Each sweep works on the box of cells the previous sweep changed, grown by one cell: an
    # edge outside it saw no change, so its flux stays zero (the same result as sweeping the
    # whole window, in a fraction of the time once the pile's slopes settle).
    r0, r1, c0, c1 = 0, h.shape[0], 0, h.shape[1]
    for _ in range(max_iter):
        hh, ll = h[r0:r1, c0:c1], loose[r0:r1, c0:c1]
        net = np.zeros_like(hh)
        worst = 0.0
        step = 0.0
        for axis in (0, 1):
            a = hh[:-1, :] if axis == 0 else hh[:, :-1]
            b = hh[1:, :] if axis == 0 else hh[:, 1:]
            la = ll[:-1, :] if axis == 0 else ll[:, :-1]
            lb = ll[1:, :] if axis == 0 else ll[:, 1:]
            with np.errstate(invalid="ignore"):
                d = a - b
                ex = np.abs(d) - limit
            ex = np.where(np.isfinite(ex) & (ex > 0), ex, 0.0)
            # A quarter of the excess per edge: a cell drains to at most four neighbours
            # in one sweep, so it never drops below the cells it feeds. Only loose soil
            # leaves a cell, at most a quarter of it per edge.
            q = np.where(d > 0, np.minimum(0.25 * ex, 0.25 * la), -np.minimum(0.25 * ex, 0.25 * lb))
            # Converged when no edge has both excess and loose soil to shed beyond the tolerance
            # (a thin loose film on a steep in-situ wall may stay: it is not a pile).
            src = np.where(d > 0, la, lb)
            worst = max(worst, float(np.max(np.minimum(ex, src), initial=0.0)))
            if axis == 0:
                net[:-1, :] -= q
                net[1:, :] += q
            else:
                net[:, :-1] -= q
                net[:, 1:] += q
            step += float(np.abs(q).sum()) * area
        if worst <= tolerance:
            break
        hh += net
        ll += net
        moved += step
        np.maximum(ll, 0.0, out=ll)  # rounding only: outflow never exceeds the loose soil
        rows = np.flatnonzero(net.any(axis=1))
        if not len(rows):
            break
        cols = np.flatnonzero(net.any(axis=0))
        r0, r1, c0, c1 = (
            max(r0 + int(rows[0]) - 1, 0),
            min(r0 + int(rows[-1]) + 2, h.shape[0]),
            max(c0 + int(cols[0]) - 1, 0),
            min(c0 + int(cols[-1]) + 2, h.shape[1]),
        )
    return moved
