"""Repairs for the final dig-order verdict: closing stands and moved stands, tested exactly.

The exact evaluation (:class:`planning.dig_order.exact.DugGroundAudit`) finds a stand
on ground dug before it - a sliver the search's grid stepped over. A closing stand
inserted after the last stand over that residue digs it from free ground
(:func:`closing_stand`); where none fits, the stand itself (or an earlier one
reaching under it) moves a little along its lane (:func:`shifted_stand`). Each edit
is accepted only if the audit's local test finds no stand newly on dug ground.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import shapely

from planning.dig_order.closing import choose_closing, ring_stands
from planning.dig_order.exact import DugGroundAudit, Residue


def closing_stand(
    audit: DugGroundAudit,
    poses: np.ndarray,
    residue: Residue,
    boundaries: np.ndarray,
    free: Callable[[list[tuple[float, float, float]]], np.ndarray],
    partial: int = 6,
    chain: int = 12,
) -> tuple[int, list[tuple[float, float, float]]] | None:
    """A stand that digs ``residue`` after every stand over it, and where it goes:
    (insertion index, one of ``boundaries`` - the indices where a stand may be
    inserted, pattern ends), stand. ``free`` says which candidate stands are clear of
    obstacles and no-drive ground. None if no candidate works.

    The stand must come after the last stand whose footprint covers the residue (else
    that one would stand on what it digs); candidates ring the residue (front zone
    ahead, front-side zones turned) and repeat the earlier stands that reach it, the
    nearest to the stand before the insertion first. It may stand on no dug ground
    and put no stand after it on dug ground (:meth:`DugGroundAudit.first_ok`). When
    no stand digs all of the residue (it is wider than a dig zone, or only part of it
    is reachable from free ground), up to ``partial`` stands digging the most of it
    are tried: the caller repeats, on what is left. Else a pair: a stand digging all
    of it that stands on dug ground itself, then one that digs that (``chain``
    candidates each). Returns the insertion index and the stands, in order.
    """
    fps = audit.footprints(poses)
    over = np.flatnonzero(shapely.intersects(fps, residue.geometry))
    last_over = int(max(over.max(), residue.index)) if len(over) else residue.index
    later = boundaries[boundaries > last_over]
    if not len(later):
        return None
    at = int(later[0])
    g = residue.geometry.representative_point()
    prev = poses[at - 1]
    cands = ring_stands(audit.machine, g.x, g.y, float(prev[0]), float(prev[1]))
    cands += [tuple(map(float, poses[j])) for j in residue.reachers]
    ok = free(cands)
    cands = [c for c, f in zip(cands, ok) if f]
    cands.sort(key=lambda c: math.hypot(c[0] - prev[0], c[1] - prev[1]))
    # The shared rule (planning.dig_order.closing) on polygons: amounts in m².
    area = residue.geometry.area
    left = [audit.undug(c, residue.geometry) for c in cands]
    complete = [audit.negligible(lf) for lf in left]
    gain = [area - lf.area for lf in left]
    k = choose_closing(cands, complete, gain, lambda c: audit.first_ok(poses, c, [at]) is not None, max(0.05, 0.1 * area), partial)
    if k is not None:
        return at, [cands[k]]
    full = [c for c, done in zip(cands, complete) if done]
    # Everything round the residue is dug (a lane end among other lanes' reach): a
    # stand digging all of it that stands on dug ground itself, and a second stand
    # after it that clears that - the first's own residue is smaller and elsewhere.
    firsts = []
    for c in full[:chain]:
        own, others_ok = audit.insertion(poses, at, [c])
        if others_ok:
            firsts.append((own[0], c))
    firsts.sort(key=lambda t: t[0])
    for _, c1 in firsts[:3]:
        p1 = np.insert(poses, at, np.asarray(c1, dtype=np.float64), axis=0)
        r1 = audit.residues(p1, only=[at])
        if not r1:
            continue
        g1 = r1[0].geometry.representative_point()
        ring = ring_stands(audit.machine, g1.x, g1.y, c1[0], c1[1])
        ring = [c for c, f in zip(ring, free(ring)) if f]
        ring = [c for c in ring if audit.negligible(audit.undug(c, r1[0].geometry))]
        ring.sort(key=lambda c: math.hypot(c[0] - c1[0], c[1] - c1[1]))
        for c2 in ring[:chain]:
            own, others_ok = audit.insertion(poses, at, [c1, c2])
            if others_ok and max(own) == 0.0:
                return at, [c1, c2]
    return None


def shifted_stand(
    audit: DugGroundAudit,
    poses: np.ndarray,
    index: int,
    shifts: np.ndarray,
    free: Callable[[list[tuple[float, float, float]]], np.ndarray],
    fix: int | None = None,
) -> int | None:
    """Which of ``shifts`` (K × 2 world offsets, smallest first) moves stand ``index``
    so that it no longer stands on dug ground (or, with ``fix``, stand ``fix`` no longer
    does: ``index`` reaches under it) and no stand near it comes to (the first such);
    None if none does. The fallback where every closing stand would stand on dug ground
    itself (late in a sequence, everything round a sliver is dug)."""
    x, y, yaw = map(float, poses[index])
    cands = [(x + dx, y + dy, yaw) for dx, dy in shifts]
    ok = free(cands)
    for k, (c, f) in enumerate(zip(cands, ok)):
        if f and audit.first_ok(poses, c, [], replace=index, fix=fix) is not None:
            return k
    return None


__all__ = ["closing_stand", "shifted_stand"]
