"""Which stand closes a residue: one rule for the grid and the exact evaluation.

A *residue* is dig ground under a stand that only earlier stands reach (the stand is
on dug ground, :mod:`planning.dig_order`). A *closing stand* inserted after every
stand over the residue, whose dig zones surely reach it, becomes its last reacher:
the ground is then dug after those stands have left. The rule that picks it:

1. candidates ring the residue, facing it (:func:`ring_stands`: the front zone's
   radii straight ahead, the front-side zones' turned), in the caller's order of
   preference (bearings towards the stand before the insertion first);
2. those that dig all of the residue come first, in that order; then those that dig
   the most of it (at least ``min_gain``, at most ``partial`` of them), most first;
3. the first that the evaluation accepts - it stands on no ground dug before it and
   puts no other stand on dug ground - is the closing stand.

:func:`planning.coverage.closing.close_pattern` applies it on the search's grid
(:class:`planning.dig_order.grid.DigOrderCheck`: amounts in grid points), and
:func:`planning.coverage.dug_ground.closing_stand` on the final audit's polygons
(:class:`planning.dig_order.exact.DugGroundAudit`: amounts in m²); each evaluation
keeps its own acceleration structure, not its own rule.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from planning.workspace import front_zone
from sitemap.machine import MachineProfile

Stand = tuple[float, float, float]


def stand_geometry(m: MachineProfile):  # noqa: ANN201 - a tuple of six
    """Where a closing stand may put a target: the front zone, its radii, the front-side
    zones and their radii, the dig reach in bearing and the yaw offsets to try."""
    fz = front_zone(m)
    radii = (0.5 * (fz.r_min + fz.r_max), fz.r_min + 0.25, fz.r_max - 0.25)
    sides = [z for z in m.zones if z.dig and z is not fz]
    side_radii = (4.5, 5.5, 6.5) if not sides else tuple(np.linspace(max(z.r_min for z in sides) + 0.5, min(z.r_max for z in sides) - 0.5, 3))
    reach = max((z.angle_max for z in m.zones if z.dig), default=fz.angle_max)
    yaw_offsets = [0.0] + [s * f * reach for f in (0.35, 0.7) for s in (1, -1)]
    return fz, radii, sides, side_radii, reach, yaw_offsets


def ring_stands(m: MachineProfile, gx: float, gy: float, x0: float, y0: float, directions: int = 24) -> list[Stand]:
    """Stands facing the point (gx, gy): the front zone's radii straight ahead, the
    front-side zones' turned; bearings nearest the one towards (x0, y0) first."""
    fz, radii, sides, side_radii, reach, yaw_offsets = stand_geometry(m)
    phi0 = math.atan2(y0 - gy, x0 - gx)
    offs = np.concatenate([[0.0], np.repeat(np.arange(1, directions // 2 + 1), 2) * np.tile([1, -1], directions // 2)])[:directions]
    out = []
    for yo in yaw_offsets:  # the ground straight ahead first, then in a front-side zone
        for d in offs * (2 * math.pi / directions):
            for r in radii if abs(yo) < fz.angle_max else side_radii:
                a = phi0 + d
                cx, cy = gx + r * math.cos(a), gy + r * math.sin(a)
                out.append((cx, cy, math.atan2(gy - cy, gx - cx) + yo))
    return out


def closing_order(complete: Sequence[bool], gain: Sequence[float], min_gain: float, partial: int | None = None) -> list[int]:
    """Indices of the candidates in the order the rule tries them: those digging all of
    the residue (``complete``) in the given order, then the others digging at least
    ``min_gain`` of it, most first (ties in the given order), at most ``partial``."""
    full = [k for k, c in enumerate(complete) if c]
    part = [k for k in np.argsort(-np.asarray(gain, dtype=np.float64), kind="stable").tolist() if not complete[k] and gain[k] >= min_gain]
    return full + (part if partial is None else part[:partial])


def choose_closing(
    cands: Sequence[Stand], complete: Sequence[bool], gain: Sequence[float], accept: Callable[[Stand], bool], min_gain: float, partial: int | None = None
) -> int | None:
    """The closing stand of the rule: the index of the first candidate, in
    :func:`closing_order`, that ``accept`` (the evaluation's test: on no dug ground,
    no other stand put on it) passes; None if none does."""
    for k in closing_order(complete, gain, min_gain, partial):
        if accept(cands[k]):
            return k
    return None


__all__ = ["choose_closing", "closing_order", "ring_stands", "stand_geometry"]
