"""Bare earth: a progressive morphological filter (Zhang et al., IEEE TGRS 2003) on the grid.

Works on the ``low`` raster (the lowest non-stray surface of each cell). Each pass
opens the surface (grey erosion then dilation with a flat square window; SciPy's
separable min/max filters, linear in the raster size whatever the window) with a
window larger than the last; a cell that the wider opening lowers by more than the
pass's height threshold lies on an object. Depressions (pits, trenches) survive any
opening, so excavations stay ground. The ground under objects is then interpolated
from the ground cells around them with GDAL's inverse-distance ``fillnodata``.

Two departures from the letter of the paper, both for tiling:

- Every pass opens ``low`` itself rather than the previous pass's surface. For
  nested square windows the two are the same (an opening by a square is unchanged by
  a further opening by a smaller square), but a direct opening depends on cells
  within ``w - 1`` only, so the halo a tile needs is the largest window, not the sum
  of all of them.
- Windows beyond ``fine_window`` run on a coarse raster: the maximum of each
  ``block`` x ``block`` cells, blocks aligned to absolute cell indices (so every tile
  sees the same blocks). The maximum keeps every object at least as wide as it is;
  a coarse pass flags a block, and within a flagged block the fine cells that stand
  above the coarse opened surface by the threshold are the object (the ground cells
  beside it in the same block are not). Linear growth in steps of ``window_step``
  costs ~25 openings up to 20 m, affordable at 1/16 of the cells.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sitemap.raster.config import GroundConfig


@dataclass(frozen=True)
class Windows:
    """Window sizes (odd) of the passes: ``fine`` in cells, ``coarse`` in blocks of
    ``block`` x ``block`` cells; ``coarse[0]`` is only the reference of the first coarse pass."""

    fine: tuple[int, ...]
    block: int
    coarse: tuple[int, ...]

    @property
    def reach_cells(self) -> int:
        """Cells beyond a cell that can change whether it is flagged."""
        fine = self.fine[-1] - 1
        coarse = (self.coarse[-1] * self.block + self.block) if len(self.coarse) > 1 else 0
        return max(fine, coarse)


def windows(cfg: GroundConfig, resolution_m: float, tile_cells: int = 512) -> Windows:
    """The pass windows for a grid of ``resolution_m`` metres (tiles of ``tile_cells``)."""
    res = resolution_m
    fine_cap = min(cfg.fine_window, cfg.max_window)
    fine = [3]
    k = 2
    while (2**k + 1) * res <= fine_cap + 1e-9:
        fine.append(2**k + 1)
        k += 1
    # Largest power-of-two block no wider than coarse_cell that tiles evenly.
    block = 1
    while block * 2 * res <= cfg.coarse_cell + 1e-9 and tile_cells % (block * 2) == 0:
        block *= 2
    coarse: list[int] = []
    if fine[-1] * res < cfg.max_window - 1e-9:
        q = max(1, fine[-1] // block)
        ref = q if q % 2 else q - 1  # largest odd window within the last fine one
        step = 2 * max(1, int(round(cfg.window_step / (2 * block * res))))
        coarse = [ref]
        while coarse[-1] * block * res < cfg.max_window - 1e-9:
            coarse.append(coarse[-1] + step)
    return Windows(tuple(fine), block, tuple(coarse))


def interp_cells(cfg: GroundConfig, resolution_m: float) -> int:
    """Search distance of the ground interpolation under objects: half the largest object + margin."""
    return int(math.ceil(cfg.max_window / 2 / resolution_m)) + 2


SPIKE_ITERATIONS = 8


def halo_cells(cfg: GroundConfig, resolution_m: float, tile_cells: int = 512) -> int:
    """Cells beyond a tile that can change its ground (spike and stray peeling, the
    widest opening, the interpolation under objects)."""
    return SPIKE_ITERATIONS + 1 + windows(cfg, resolution_m, tile_cells).reach_cells + 1 + interp_cells(cfg, resolution_m)


def _opening(surface: np.ndarray, w: int) -> np.ndarray:
    """Grey opening that ignores unknown cells (NaN) instead of letting them win."""
    eroded = ndimage.minimum_filter(np.where(np.isnan(surface), np.inf, surface), size=w, mode="nearest")
    eroded[np.isinf(eroded)] = -np.inf
    opened = ndimage.maximum_filter(eroded, size=w, mode="nearest")
    opened[np.isinf(opened)] = np.nan
    return opened


def low_spikes(surface: np.ndarray, depth: float, iterations: int = SPIKE_ITERATIONS) -> np.ndarray:
    """Cells lower than all 8 neighbours by more than ``depth``: below-ground noise
    (multipath streaks), not an excavation, which spans many cells. The extended local
    minimum test of PDAL's ``filters.elm``, repeated so a streak is peeled from its
    deepest cell up."""
    ring = np.ones((3, 3), dtype=bool)
    ring[1, 1] = False
    out = np.zeros(surface.shape, dtype=bool)
    cur = surface.copy()
    for _ in range(iterations):
        nb_min = ndimage.minimum_filter(np.where(np.isnan(cur), np.inf, cur), footprint=ring, mode="constant", cval=np.inf)
        with np.errstate(invalid="ignore"):
            new = np.isfinite(cur) & np.isfinite(nb_min) & (cur < nb_min - depth)
        if not new.any():
            break
        out |= new
        cur[new] = np.nan
    return out


def _block_max(a: np.ndarray, b: int) -> np.ndarray:
    """Maximum of each ``b`` x ``b`` block of ``a`` (shape a multiple of ``b``), ignoring NaN."""
    if b == 1:
        return a.copy()
    r, c = a.shape
    m = np.where(np.isnan(a), -np.inf, a).reshape(r // b, b, c // b, b).max(axis=(1, 3))
    m[np.isinf(m)] = np.nan
    return m


def _up(a: np.ndarray, b: int) -> np.ndarray:
    return a if b == 1 else np.repeat(np.repeat(a, b, axis=0), b, axis=1)


def object_mask(low: np.ndarray, cfg: GroundConfig, resolution_m: float, unit_m: float = 1.0, tile_cells: int = 512, map_: Callable = map) -> np.ndarray:
    """True where a measured cell lies on an object rather than the ground.

    ``low``'s first row and column must sit on a block boundary of absolute cell
    indices (any multiple of the tile size is), its shape a multiple of the block.
    Every pass opens ``low`` (or its block maximum) itself, so the openings are
    independent: ``map_`` (a thread pool's map) computes them side by side.
    """
    win = windows(cfg, resolution_m, tile_cells)
    valid = np.isfinite(low)
    nonground = np.zeros(low.shape, dtype=bool)
    cell = resolution_m / unit_m  # cell size in height units
    dh0, dh_max = cfg.dh0 / unit_m, cfg.dh_max / unit_m

    def threshold(dw_cells: float, first: bool = False) -> float:
        return dh0 if first else min(cfg.slope * dw_cells * cell + dh0, dh_max)

    coarse_passes = len(win.coarse) > 1
    b = win.block
    coarse = _block_max(low, b) if coarse_passes else None
    jobs = [(low, w) for w in win.fine] + ([(coarse, w) for w in win.coarse] if coarse_passes else [])
    opened_all = list(map_(lambda job: _opening(*job), jobs))
    prev_w, prev = 1, low
    for k, (w, opened) in enumerate(zip(win.fine, opened_all)):
        with np.errstate(invalid="ignore"):
            nonground |= valid & (prev - opened > threshold(w - prev_w, k == 0))
        prev_w, prev = w, np.where(valid, opened, np.nan)
    if coarse_passes:
        c_valid = np.isfinite(coarse)
        opened_c = [np.where(c_valid, o, np.nan) for o in opened_all[len(win.fine) :]]
        for w_prev, w, prev_c, opened in zip(win.coarse[:-1], win.coarse[1:], opened_c[:-1], opened_c[1:]):
            dh = threshold((w - w_prev) * b)
            with np.errstate(invalid="ignore"):
                flagged = prev_c - opened > dh
                if flagged.any():
                    nonground |= valid & _up(flagged, b) & (low - _up(opened, b) > dh)
    return nonground


def interpolate_under(values: np.ndarray, known: np.ndarray, target: np.ndarray, distance_cells: int) -> np.ndarray:
    """``values`` where ``known``; inverse-distance fill from known cells at other ``target`` cells
    within ``distance_cells``; NaN elsewhere (GDAL leaves unreachable cells at their NaN input)."""
    from rasterio.errors import NotGeoreferencedWarning
    from rasterio.fill import fillnodata

    out = np.where(known, values, np.nan)
    if known.any() and (target & ~known).any():
        with warnings.catch_warnings():  # a bare array has no georeferencing, and needs none here
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            out = fillnodata(out, mask=known.astype(np.uint8), max_search_distance=float(distance_cells), smoothing_iterations=0)
    return np.where(target, out, np.nan)


def bare_earth(
    low: np.ndarray, cfg: GroundConfig, resolution_m: float, unit_m: float = 1.0, tile_cells: int = 512, map_: Callable = map
) -> tuple[np.ndarray, np.ndarray]:
    """(ground, objects): ground heights at measured cells (objects interpolated) and the object mask."""
    objects = object_mask(low, cfg, resolution_m, unit_m, tile_cells, map_)
    measured = np.isfinite(low)
    # The cells round an object hold its foot and its face as well as ground (mixed
    # cells, not always flagged): they are interpolated too, not used as seeds.
    objects = measured & ndimage.binary_dilation(objects, structure=np.ones((3, 3), dtype=bool))
    ground_cells = measured & ~objects
    ground = interpolate_under(low, ground_cells, measured, interp_cells(cfg, resolution_m))
    return ground, objects
