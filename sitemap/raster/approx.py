"""Approximate reprojection of point clouds, the way GDAL's approximate transformer does it.

``gdalwarp -et`` evaluates the exact transform at a few control points, interpolates
linearly between them and checks the interpolation against the exact transform at a
midpoint; where the error exceeds the threshold it falls back to exact points. Here the
same for scattered 3-D points: the source space is cut into a fixed lattice of cubes
(``spacing`` source units, a power of two so cube indices and offsets are exact); per
chunk, pyproj transforms the 8 corners and the centre of every cube the chunk touches,
and every point is mapped by its cube's affine map: the mean of the corners at the
centre, the mean edge differences as the gradient (first order, like GDAL's linear
interpolation; a trilinear map was 1.8x the CPU for the same error, which is set by the
second-order terms both leave out). A cube where that map misses the exact result by
more than ``tolerance`` (any output axis) at any of its 9 control points has its points
transformed exactly.

Why: the exact ECEF -> UTM transform (geodetic inversion plus the Poder/Engsager
Transverse Mercator series) costs as much CPU as decoding the LAZ. The map is smooth at
the scale of a cube (Earth's curvature: ~``spacing**2 / (4 R)`` = 10 um for 16 m cubes,
checked, not assumed), so the interpolation error is ~100x below the LAS millimetre scale.

Everything depends only on the point and the fixed lattice (control points sit at
absolute multiples of ``spacing``), never on the chunk, so results are identical
whatever the chunking. No library does this for scattered points: PROJ and GDAL offer
it only inside gdalwarp's scanline loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Exact = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]

# Corner offsets (di, dj, dk) of a cube, in the order its control points are transformed.
_CORNERS = [(di, dj, dk) for di in (0, 1) for dj in (0, 1) for dk in (0, 1)]


MAX_BOX_CUBES = 4_000_000  # lattice cubes in a chunk's bounding box; beyond: exact transform


def power_of_two(length: float) -> float:
    """The power of two nearest (geometrically) to ``length``."""
    return float(2.0 ** round(np.log2(length)))


@dataclass
class ApproxStats:
    points: int = 0  # points transformed
    exact_points: int = 0  # of which by the exact fallback
    cubes: int = 0  # lattice cubes checked
    cubes_failed: int = 0  # cubes whose check point exceeded the tolerance
    max_check_error: float = 0.0  # largest interpolation error seen at a check point (output units)


class ApproxTransform:
    """Per-cube affine interpolation of ``exact`` on a lattice of ``spacing`` cubes, checked per cube.

    ``exact(x, y, z) -> (X, Y, Z)`` is the exact transform (new arrays); ``spacing`` is
    per source axis (source units, powers of two); ``tolerance`` in output units (all
    three axes). A chunk whose bounding box spans more than ``MAX_BOX_CUBES`` cubes is
    transformed exactly.
    """

    def __init__(self, exact: Exact, spacing: tuple[float, float, float], tolerance: float) -> None:
        self.exact = exact
        self.spacing = np.asarray(spacing, dtype=np.float64)
        self.tolerance = float(tolerance)
        self.stats = ApproxStats()

    def __call__(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Transform float64 arrays in place (returned for convenience). Non-finite points go the exact way."""
        n = x.size
        self.stats.points += n
        if n == 0:
            return x, y, z
        sx, sy, sz = self.spacing
        fx, fy, fz = x / sx, y / sy, z / sz  # exact: the spacings are powers of two
        # One reduction instead of three elementwise tests: a NaN or inf makes the sum non-finite.
        all_ok = bool(np.isfinite(fx.sum() + fy.sum() + fz.sum()))
        if not all_ok:
            ok = np.isfinite(fx) & np.isfinite(fy) & np.isfinite(fz)
            if not ok.any():
                return self._exact_in_place(x, y, z, np.ones(n, dtype=bool))
            # Stand-ins inside the lattice box of the finite points (their result is replaced by the exact one).
            first = int(np.argmax(ok))
            fx, fy, fz = (np.where(ok, f, f[first]) for f in (fx, fy, fz))
        i, j, k = np.floor(fx), np.floor(fy), np.floor(fz)
        i0, j0, k0 = i.min(), j.min(), k.min()
        ni, nj, nk = int(i.max() - i0) + 1, int(j.max() - j0) + 1, int(k.max() - k0) + 1
        if ni * nj * nk > MAX_BOX_CUBES:  # a chunk spread over a huge region: not worth a lattice
            return self._exact_in_place(x, y, z, np.ones(n, dtype=bool))
        fx -= i
        fy -= j
        fz -= k
        cell = (i * (nj * nk) + j * nk + k - ((i0 * nj + j0) * nk + k0)).astype(np.intp)  # exact: small integers in float64
        occupied = np.flatnonzero(np.bincount(cell, minlength=ni * nj * nk))
        coef, bad = self._cubes(i0, j0, k0, nj, nk, ni * nj * nk, occupied)
        self.stats.cubes += int(occupied.size)
        self.stats.cubes_failed += int(bad[occupied].sum())
        fallback = bad[cell] if bad.any() else None
        if not all_ok:
            fallback = ~ok if fallback is None else (fallback | ~ok)
        if fallback is not None and not fallback.any():
            fallback = None
        src = (x[fallback], y[fallback], z[fallback]) if fallback is not None else None
        for out, c in zip((x, y, z), coef):
            # f = c0 + c1 fx + c2 fy + c3 fz (fx, fy, fz: the offsets in the cube, 0..1)
            np.take(c[0], cell, out=out)
            for m, cm in zip((fx, fy, fz), c[1:]):
                out += np.take(cm, cell) * m
        if src is not None:
            gx, gy, gz = self.exact(*src)
            x[fallback], y[fallback], z[fallback] = gx, gy, gz
            self.stats.exact_points += int(np.count_nonzero(fallback))
        return x, y, z

    # -- helpers -------------------------------------------------------------------------
    def _exact_in_place(self, x, y, z, mask):
        """Overwrite the points under ``mask`` with their exact transform."""
        gx, gy, gz = self.exact(x[mask], y[mask], z[mask])
        x[mask], y[mask], z[mask] = gx, gy, gz
        self.stats.exact_points += int(np.count_nonzero(mask))
        return x, y, z

    def _cubes(self, i0: float, j0: float, k0: float, nj: int, nk: int, n_box: int, occupied: np.ndarray):
        """Affine coefficients (3 outputs x 4 x ``n_box`` cubes, NaN where not occupied)
        of the occupied cubes of the box, and whether a cube's map misses the exact
        transform by more than the tolerance at one of its corners or its centre."""
        s = self.spacing
        ci = (occupied // (nj * nk) + i0, occupied // nk % nj + j0, occupied % nk + k0)
        # Corners of every occupied cube (shared corners are transformed once per cube:
        # the values are the same, and a chunk occupies few cubes), then the centres.
        pts = [np.concatenate([(ci[a] + d[a]) * s[a] for d in _CORNERS] + [(ci[a] + 0.5) * s[a]]) for a in range(3)]
        vals = self.exact(*pts)
        m = occupied.size
        coef = []
        err = np.zeros(m)
        for v in vals:
            v = np.asarray(v, dtype=np.float64)
            c = {d: v[q * m : (q + 1) * m] for q, d in enumerate(_CORNERS)}
            truth = v[8 * m :]
            mean = sum(c.values()) / 8.0
            # gradient along each axis: the mean of the cube's 4 edge differences on it
            grad = [sum(c[d] - c[tuple(0 if q == ax else d[q] for q in range(3))] for d in _CORNERS if d[ax]) / 4.0 for ax in range(3)]
            a0 = mean - 0.5 * (grad[0] + grad[1] + grad[2])
            with np.errstate(invalid="ignore"):
                e = np.abs(mean - truth)
                for d in _CORNERS:
                    e = np.fmax(e, np.abs(a0 + grad[0] * d[0] + grad[1] * d[1] + grad[2] * d[2] - c[d]))
                err = np.fmax(err, e)
            full = np.full((4, n_box), np.nan)
            full[:, occupied] = (a0, *grad)
            coef.append(full)
        finite = np.all([np.isfinite(a[:, occupied]).all(axis=0) for a in coef], axis=0) & np.isfinite(err)
        bad = np.zeros(n_box, dtype=bool)
        bad[occupied] = ~finite | (err > self.tolerance)
        if finite.any():
            self.stats.max_check_error = max(self.stats.max_check_error, float(err[finite].max()))
        return coef, bad
