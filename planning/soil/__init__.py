"""Volumetric soil simulation on the site's elevation grid (paper §III-C, eqs. 4-5).

The state is a :class:`SoilState` (elevation, target surface, loose thickness on
the 0.1 m site grid). Two operations change it in place:

* ``apply_scoop(state, scoop)`` - remove the soil above the bucket edge's swept
  path (eq. 4); ``scoop`` is a :class:`Sweep` or anything with a ``.sweep``
  (a :class:`planning.digging.Scoop`). Never below the target or ``h_max`` under
  the surface; returns a :class:`ScoopResult` with the volume now in the bucket.
* ``apply_dump(state, x, y, heading, volume_m3)`` - deposit a bucket's volume
  (times the swell factor) as N bucket-slice Gaussians (eq. 5), then relax loose
  soil to the angle of repose; returns a :class:`DumpResult`.

Example::

    state = SoilState.from_grid(site_grid)             # layers elevation, target_elevation
    got = apply_scoop(state, scoop)                     # scoop from planning.digging.plan_scoop
    apply_dump(state, x, y, heading, got.volume_m3)     # mass conserved (swell 1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planning.soil.config import SoilConfig
from planning.soil.dump import gaussian_deposit, relax_repose
from planning.soil.state import SoilState
from planning.soil.sweep import Sweep, sweep_cut, sweep_volume
from sitemap.errors import SitemapError

__all__ = [
    "DumpResult",
    "ScoopResult",
    "SoilConfig",
    "SoilState",
    "Sweep",
    "apply_dump",
    "apply_scoop",
    "settle",
    "sweep_cut",
    "sweep_volume",
]


@dataclass(frozen=True)
class ScoopResult:
    volume_m3: float  # soil removed from the grid, now in the bucket
    drag_length_m: float  # how far the edge travelled before the bucket was full or the drag ended
    cells: int  # cells lowered


@dataclass(frozen=True)
class DumpResult:
    volume_m3: float  # soil added to the grid (scooped volume x swell factor)
    relaxed_m3: float  # soil the angle-of-repose relaxation moved (0 when off)
    cells: int  # cells raised by the deposit


def _sweep_of(scoop) -> Sweep:
    sw = scoop if isinstance(scoop, Sweep) else getattr(scoop, "sweep", None)
    if not isinstance(sw, Sweep):
        raise TypeError("apply_scoop needs a Sweep or an object with a .sweep (planning.digging.Scoop)")
    return sw


def apply_scoop(state: SoilState, scoop) -> ScoopResult:
    """Remove the soil the scoop cuts (eq. 4), in place; loose soil goes first."""
    sw = _sweep_of(scoop)
    reach = sw.length + sw.width + 2 * state.resolution
    rs, cs = state.window(sw.x0 - reach, sw.y0 - reach, sw.x0 + reach, sw.y0 + reach)
    if rs.stop <= rs.start or cs.stop <= cs.start:
        return ScoopResult(0.0, 0.0, 0)
    px, py = state.centers(rs, cs)
    cut, vol, drag = sweep_cut(px, py, state.available_depth(rs, cs), sw, state.resolution)
    hit = cut > 0
    state.elevation[rs, cs] -= cut
    lo = state.loose[rs, cs]
    state.loose[rs, cs] = np.maximum(lo - cut, 0.0)
    return ScoopResult(vol, drag, int(hit.sum()))


def settle(state: SoilState, rs: slice, cs: slice, config: SoilConfig | None = None) -> float:
    """Relax the loose soil of the window ``(rs, cs)`` to the angle of repose, in place; returns the
    volume moved (m3). Volume stays in the window. A scoop that undercuts a pile (the bucket cut
    the ground it stood on) leaves it steeper than the slope; the local planner's spill check
    settles such soil before judging a dump (planning.local.dump_selection)."""
    cfg = config or SoilConfig()
    h, lo = state.elevation[rs, cs], state.loose[rs, cs]
    if not cfg.relax or h.size == 0:
        return 0.0
    return relax_repose(h, lo, state.resolution, cfg.repose_angle_deg, cfg.relax_tolerance, cfg.relax_max_iter)


def apply_dump(
    state: SoilState,
    x: float,
    y: float,
    heading: float,
    volume_m3: float,
    width: float = 1.0,
    config: SoilConfig | None = None,
    keep_off: np.ndarray | None = None,
) -> DumpResult:
    """Deposit ``volume_m3 x swell`` at the bucket position ``(x, y)`` (site CRS), in place.

    ``heading``: the bucket's heading (rad, CCW from +x; the direction its opening
    faces, e.g. radially outward from the cabin); ``width``: the cutting edge width
    (``machine.digging.bucket_width``). Raises :class:`SitemapError` if the dump
    point has no elevation within the deposit's reach. ``keep_off`` (the state's shape):
    cells the deposit must not land on - each slice's share goes onto its other cells, as
    where there is no elevation (an operator places the bucket so nothing drops there; the
    repose relaxation may still move loose soil onto them).
    """
    cfg = config or SoilConfig()
    if not (volume_m3 >= 0 and math.isfinite(volume_m3)):
        raise SitemapError(f"dump volume must be a finite number >= 0, got {volume_m3}")
    vol = volume_m3 * cfg.swell_factor
    if vol == 0:
        return DumpResult(0.0, 0.0, 0)
    reach = cfg.dump_truncate_sigma * max(cfg.dump_sigma_along, cfg.dump_sigma_across) + 0.5 * width
    rs, cs = state.window(x - reach, y - reach, x + reach, y + reach)
    if rs.stop <= rs.start or cs.stop <= cs.start:
        raise SitemapError(f"dump point ({x:.2f}, {y:.2f}) lies outside the grid")
    px, py = state.centers(rs, cs)
    known = np.isfinite(state.elevation[rs, cs])
    if keep_off is not None:
        known &= ~keep_off[rs, cs]
    try:
        add = gaussian_deposit(px, py, known, x, y, heading, vol, width, cfg.dump_slices, cfg.dump_sigma_along, cfg.dump_sigma_across, state.cell_area)
    except ValueError:
        raise SitemapError(f"dump point ({x:.2f}, {y:.2f}) has no elevation within {reach:.1f} m") from None
    state.elevation[rs, cs] += add
    state.loose[rs, cs] += add
    relaxed = 0.0
    if cfg.relax:
        # Relax in a margin around the deposit: the pile spreads outward from it.
        m = reach + 1.5
        rr, cc = state.window(x - m, y - m, x + m, y + m)
        h = state.elevation[rr, cc]
        lo = state.loose[rr, cc]
        relaxed = relax_repose(h, lo, state.resolution, cfg.repose_angle_deg, cfg.relax_tolerance, cfg.relax_max_iter)
    return DumpResult(float(add.sum() * state.cell_area), relaxed, int((add > 0).sum()))
