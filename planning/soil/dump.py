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
    """Relax ``h`` (and ``loose``) in place; returns the volume moved (m3).

    Each sweep, every cell steeper than the repose slope toward some of its 4-neighbours
    sheds its largest excess (at most its loose soil; for a step of more than twice the
    slope, only so much that the pair is not steeper the other way), split over those
    neighbours in proportion to their excess (the thermal-erosion rule of Musgrave et al.
    1989, over-relaxed). Shedding the whole excess leaves the step below the slope with
    room for the soil still coming down: a pile settles in about a tenth of the sweeps a
    fixed quarter (or half) per edge needs, and comes to rest a little below the critical
    slope (an 8-dump pile stands ~10 % lower and ~2 % wider), as avalanching soil does.
    """
    limit = resolution * math.tan(math.radians(repose_deg))
    area = resolution * resolution
    moved = 0.0
    # Each sweep works on the box of cells the previous sweep changed, grown by one cell: an
    # edge outside it saw no change, so its flux stays zero (the same result as sweeping the
    # whole window, in a fraction of the time once the pile's slopes settle).
    r0, r1, c0, c1 = 0, h.shape[0], 0, h.shape[1]
    for _ in range(max_iter):
        hh, ll = h[r0:r1, c0:c1], loose[r0:r1, c0:c1]
        with np.errstate(invalid="ignore"):
            d0 = hh[:-1, :] - hh[1:, :]  # row i above row i+1
            d1 = hh[:, :-1] - hh[:, 1:]
        e0 = np.abs(d0) - limit
        e1 = np.abs(d1) - limit
        e0 = np.where(e0 > 0, e0, 0.0)  # NaN (no elevation) compares False: no flux
        e1 = np.where(e1 > 0, e1, 0.0)
        # excess of each cell toward each neighbour it stands above
        down0 = np.where(d0 > 0, e0, 0.0)  # cell (i, j) -> (i+1, j)
        up0 = e0 - down0  # cell (i+1, j) -> (i, j)
        down1 = np.where(d1 > 0, e1, 0.0)  # cell (i, j) -> (i, j+1)
        up1 = e1 - down1  # cell (i, j+1) -> (i, j)
        tot = np.zeros_like(hh)
        top = np.zeros_like(hh)
        tot[:-1, :] += down0
        tot[1:, :] += up0
        tot[:, :-1] += down1
        tot[:, 1:] += up1
        np.maximum(top[:-1, :], down0, out=top[:-1, :])
        np.maximum(top[1:, :], up0, out=top[1:, :])
        np.maximum(top[:, :-1], down1, out=top[:, :-1])
        np.maximum(top[:, 1:], up1, out=top[:, 1:])
        # Converged when no cell has both excess and loose soil to shed beyond the tolerance
        # (a thin loose film on a steep in-situ wall may stay: it is not a pile).
        if float(np.max(np.minimum(top, ll), initial=0.0)) <= tolerance:
            break
        out = np.minimum(np.minimum(top, limit + 0.5 * top), ll)
        share = np.divide(out, tot, out=np.zeros_like(tot), where=tot > 0)
        q0 = down0 * share[:-1, :] - up0 * share[1:, :]  # flux (i, j) -> (i+1, j)
        q1 = down1 * share[:, :-1] - up1 * share[:, 1:]  # flux (i, j) -> (i, j+1)
        net = np.zeros_like(hh)
        net[:-1, :] -= q0
        net[1:, :] += q0
        net[:, :-1] -= q1
        net[:, 1:] += q1
        hh += net
        ll += net
        moved += float(out.sum()) * area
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
