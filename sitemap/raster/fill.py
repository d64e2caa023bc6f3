"""Hole filling for small occlusions only.

A hole is a connected set of cells without a measurement (8-connected, SciPy
``label``). It is filled only if it is enclosed (does not touch the edge of the
raster it is found in), its bounding box is at most ``max_cells`` along both axes,
and the cells round it lie on one plane within ``max_rim_residual``. Larger gaps are
real unknowns (the far side of a wall, an unscanned area) and stay nodata; so does a
small hole at a step (the shadow at the foot of a wall, a gap beside a fence rail),
where interpolating between the top and the bottom of the step gives a height that
is on neither. Values come from GDAL's inverse-distance ``fillnodata``.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import ndimage

_EIGHT = np.ones((3, 3), dtype=bool)


def small_holes(covered: np.ndarray, max_cells: int, values: np.ndarray | None = None, max_rim_residual: float = np.inf) -> np.ndarray:
    """Mask of the enclosed holes of ``~covered`` at most ``max_cells`` across (and,
    given ``values``, whose rim fits a plane within ``max_rim_residual``)."""
    out = np.zeros(covered.shape, dtype=bool)
    if max_cells < 1:
        return out
    labels, n = ndimage.label(~covered, structure=_EIGHT)
    if n == 0:
        return out
    rows, cols = covered.shape
    keep = np.zeros(n + 1, dtype=bool)
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        r, c = sl
        if r.start == 0 or c.start == 0 or r.stop == rows or c.stop == cols:
            continue  # open to the outside: not a hole
        keep[k] = (r.stop - r.start) <= max_cells and (c.stop - c.start) <= max_cells
    if values is not None and np.isfinite(max_rim_residual) and keep.any():
        keep &= _rim_is_plane(labels * keep[labels], covered, values, n, max_rim_residual)
    return keep[labels]


def _rim_is_plane(labels: np.ndarray, covered: np.ndarray, values: np.ndarray, n: int, tol: float) -> np.ndarray:
    """Per hole label: do the measured cells touching it fit a plane within ``tol``?

    Least squares on the rim cells (8-neighbours of the hole; a cell may be on the rim
    of two holes), all holes at once from per-label moment sums (no library fits many
    small masked planes). Coordinates are relative to each hole's first rim cell so the
    sums stay well conditioned; nothing depends on the label numbering.
    """
    rows, cols = labels.shape
    pad = np.pad(labels, 1)
    pairs = []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            nb = pad[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
            m = covered & (nb > 0)
            cell = np.flatnonzero(m)
            pairs.append(nb.ravel()[cell].astype(np.int64) * (rows * cols) + cell)
    key = np.unique(np.concatenate(pairs))
    ok = np.zeros(n + 1, dtype=bool)
    if key.size == 0:
        return ok
    lab, cell = key // (rows * cols), key % (rows * cols)
    rr, cc = np.divmod(cell, cols)
    z = values.ravel()[cell].astype(np.float64)
    first = np.searchsorted(lab, lab)  # pairs are sorted by label: each label's first rim cell
    u, v, w = (rr - rr[first]).astype(np.float64), (cc - cc[first]).astype(np.float64), z - z[first]
    S = {
        k: np.bincount(lab, weights=t, minlength=n + 1)
        for k, t in (("1", np.ones_like(u)), ("u", u), ("v", v), ("uu", u * u), ("vv", v * v), ("uv", u * v), ("w", w), ("uw", u * w), ("vw", v * w))
    }
    A = np.empty((n + 1, 3, 3))
    A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = S["1"], S["u"], S["v"]
    A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = S["u"], S["uu"], S["uv"]
    A[:, 2, 0], A[:, 2, 1], A[:, 2, 2] = S["v"], S["uv"], S["vv"]
    rhs = np.stack([S["w"], S["uw"], S["vw"]], axis=1)
    solvable = (S["1"] >= 3) & (np.abs(np.linalg.det(A)) > 1e-9)
    coef = np.zeros((n + 1, 3))
    if solvable.any():
        coef[solvable] = np.linalg.solve(A[solvable], rhs[solvable][..., None])[..., 0]
    resid = np.abs(w - (coef[lab, 0] + coef[lab, 1] * u + coef[lab, 2] * v))
    worst = np.zeros(n + 1)
    np.maximum.at(worst, lab, resid)
    ok[1:] = solvable[1:] & (worst[1:] <= tol)
    return ok


def fill_holes(values: np.ndarray, holes: np.ndarray, max_cells: int, smoothing_iterations: int = 0) -> np.ndarray:
    """``values`` with the ``holes`` cells interpolated from the measured cells around them."""
    from rasterio.errors import NotGeoreferencedWarning
    from rasterio.fill import fillnodata

    if not holes.any():
        return values
    known = np.isfinite(values)
    with warnings.catch_warnings():  # a bare array has no georeferencing, and needs none here
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        filled = fillnodata(
            values.astype(np.float64, copy=True),
            mask=known.astype(np.uint8),
            max_search_distance=float(max_cells + 1),
            smoothing_iterations=smoothing_iterations,
        )
    return np.where(holes, filled, values)


def gaps(covered: np.ndarray, resolution: float) -> dict:
    """Summary of the unmeasured gaps that are enclosed by data (the ones left unfilled)."""
    labels, n = ndimage.label(~covered, structure=_EIGHT)
    rows, cols = covered.shape
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    found = []
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        r, c = sl
        if r.start == 0 or c.start == 0 or r.stop == rows or c.stop == cols:
            continue
        found.append((int(sizes[k]), r.start, r.stop, c.start, c.stop))
    found.sort(reverse=True)
    area = resolution * resolution
    return {
        "count": len(found),
        "cells": int(sum(f[0] for f in found)),
        "area": float(sum(f[0] for f in found) * area),
        "largest": [{"cells": f[0], "area": f[0] * area, "rows": [int(f[1]), int(f[2])], "cols": [int(f[3]), int(f[4])]} for f in found[:10]],
    }
