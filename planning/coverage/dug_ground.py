"""The final audit of a plan: no base pose stands on dug ground, tested in the plane.

Which stand digs a patch of ground is the local planner's choice; the only safe
reading of a pose sequence is that a patch is dug by the *last* stand whose dig
zones reach it. Stand ``i`` is then on dug ground iff its footprint covers dig
ground that an earlier stand reaches and no later one does:

    R_i = F_i ∩ D ∩ (∪_{j<i} Z_j) \\ (∪_{k>i} Z_k)  ≠ ∅

The planner's search tests this on a grid of points (:class:`DigOrderCheck`, fast
enough for thousands of candidate patterns); a grid cannot see a sliver thinner than
its spacing, and a benchmark's raster (or the ground itself) may. This module
evaluates ``R_i`` with polygons: earlier stands' zones as polygons that contain the
exact annular sectors, later stands' as polygons they contain, so a stand that
passes passes on every sampling of the ground, down to ``tolerance`` (residues
thinner than that are float noise along shared edges). It runs once on the finished
sequence of all areas, and a failing stand gets a closing stand inserted after the
last stand over its residue that digs the residue from free ground
(:func:`repair_dug_ground`).

No geometry library offers "last reacher" regions; the set algebra is shapely's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.coverage.closing import ring_stands
from planning.workspace import footprint_half_extents
from sitemap.machine import MachineProfile, Zone


def _sector(zone: Zone, segments: int, outer: bool, eps: float) -> np.ndarray:
    """Ring (K × 2, machine frame) of a polygon containing (``outer``) or contained in
    the zone's annular sector, with ``eps`` of slack either way."""
    span = zone.angle_max - zone.angle_min
    n = max(2, int(math.ceil(segments * span / (2 * math.pi))))
    sec = 1.0 / math.cos(span / (2 * n))  # a chord of the circle lies this factor inside its vertices
    if outer:
        r_out, r_in = (zone.r_max + eps) * sec, max(zone.r_min - eps, 0.0)
        da = eps / max(zone.r_min, 1e-3) if zone.r_min > 0 else 0.0
    else:
        r_out, r_in = zone.r_max - eps, (zone.r_min + eps) * sec if zone.r_min > 0 else 0.0
        da = -eps / max(zone.r_min, 1e-3) if zone.r_min > 0 else 0.0
    a = np.linspace(zone.angle_min - da, zone.angle_max + da, n + 1)
    ring = [np.column_stack([r_out * np.cos(a), r_out * np.sin(a)])]
    # The outer polygon's inner chords cut inside r_min (it grows); the inner one's
    # vertices sit outside r_min by the secant factor so its chords stay outside.
    ring.append(np.column_stack([r_in * np.cos(a[::-1]), r_in * np.sin(a[::-1])]) if r_in > 0 else np.zeros((1, 2)))
    return np.vstack(ring)


def _no_worse(after: dict[int, float], before: dict[int, float]) -> bool:
    """Every stand on dug ground ``after`` a change (index -> area) was on as much before."""
    return all(k in before and a <= before[k] * (1 + 1e-9) + 1e-12 for k, a in after.items())


def _place(ring: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Polygons of ``ring`` (machine frame) at each pose (N × 3)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, None, 0] + c * ring[None, :, 0] - s * ring[None, :, 1]
    y = poses[:, None, 1] + s * ring[None, :, 0] + c * ring[None, :, 1]
    xy = np.stack([x, y], axis=-1)
    return shapely.polygons(np.concatenate([xy, xy[:, :1]], axis=1))


@dataclass
class Residue:
    """Dug ground under stand ``index`` and the earlier stands that reach it."""

    index: int
    geometry: BaseGeometry
    reachers: list[int]


class DugGroundAudit:
    """``R_i`` of every stand of a sequence over the dig ground ``dig``.

    ``shrink``: the footprint (no safety margin) shrinks by this, so touching dug
    ground at its edge does not count; ``tolerance``: residues that vanish when shrunk
    by it are float noise; ``segments``: polygon vertices per full circle of a zone arc.
    """

    def __init__(self, machine: MachineProfile, dig: BaseGeometry, shrink: float = 0.1, tolerance: float = 1e-3, segments: int = 360) -> None:
        self.machine = machine
        self.dig = dig
        shapely.prepare(dig)
        self.tolerance = float(tolerance)
        self.shrink = float(shrink)
        zones = [z for z in machine.zones if z.dig]
        if not zones:
            raise ValueError("machine profile has no dig zone")
        eps = 1e-6
        self._outer = [_sector(z, segments, True, eps) for z in zones]
        self._inner = [_sector(z, segments, False, eps) for z in zones]
        hl, hw = footprint_half_extents(machine, margin=False)
        hl, hw = max(hl - shrink, 1e-3), max(hw - shrink, 1e-3)
        self._fp = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        self._cache: dict[str, dict[tuple[float, float, float], list]] = {}

    # -- geometry of a sequence ------------------------------------------------------------

    def footprints(self, poses: np.ndarray) -> np.ndarray:
        return self._cached(poses, "fp", [self._fp])

    def zones(self, poses: np.ndarray, outer: bool) -> tuple[np.ndarray, np.ndarray]:
        """Dig-zone polygons of the poses (grown if ``outer``, else shrunk) and the pose
        of each (zone-major: all poses' first zone, then the second, ...)."""
        rings = self._outer if outer else self._inner
        polys = self._cached(poses, "outer" if outer else "inner", rings)
        owner = np.tile(np.arange(len(poses)), len(rings))
        return polys, owner

    def _cached(self, poses: np.ndarray, kind: str, rings: list[np.ndarray]) -> np.ndarray:
        """Polygons of ``rings`` placed at each pose, zone-major; each pose's placed
        once (the repairs test the same stands in many combinations)."""
        cache = self._cache.setdefault(kind, {})
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        keys = [tuple(p) for p in poses.tolist()]
        missing = [k for k in dict.fromkeys(keys) if k not in cache]
        if missing:
            arr = np.asarray(missing, dtype=np.float64)
            placed = [_place(r, arr) for r in rings]
            for j, k in enumerate(missing):
                cache[k] = [pl[j] for pl in placed]
        if not keys:
            return np.empty(0, dtype=object)
        out = np.empty(len(rings) * len(keys), dtype=object)
        for r in range(len(rings)):
            out[r * len(keys) : (r + 1) * len(keys)] = [cache[k][r] for k in keys]
        return out

    def _residue(self, fp, earlier: np.ndarray, later: np.ndarray) -> BaseGeometry | None:
        """``fp ∩ D ∩ ∪ earlier \\ ∪ later`` if it is more than float noise, else None."""
        if not len(earlier):
            return None
        e = shapely.intersection(fp, shapely.union_all(earlier))
        if e.is_empty or e.area == 0.0:
            return None
        x0, y0, x1, y1 = e.bounds
        e = shapely.intersection(e, shapely.clip_by_rect(self.dig, x0, y0, x1, y1))
        if e.is_empty or e.area == 0.0:
            return None
        if len(later):
            e = shapely.difference(e, shapely.union_all(later))
        if e.is_empty or shapely.buffer(e, -self.tolerance).is_empty:
            return None
        return e

    def residues(self, poses: np.ndarray, only: list[int] | None = None) -> list[Residue]:
        """Every stand of ``poses`` (N × 3, execution order) that stands on dug ground
        (of the stands ``only``, if given)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if len(poses) < 2:
            return []
        fps = self.footprints(poses)
        sel = np.arange(len(poses)) if only is None else np.asarray(sorted(set(only)), dtype=np.int64)
        outer, own_o = self.zones(poses, True)
        inner, own_i = self.zones(poses, False)
        fi, zq = shapely.STRtree(outer).query(fps[sel], predicate="intersects")
        fi = sel[fi]
        keep = own_o[zq] < fi
        fi, zq = fi[keep], zq[keep]
        li, lq = shapely.STRtree(inner).query(fps[sel], predicate="intersects")
        li = sel[li]
        keep = own_i[lq] > li
        li, lq = li[keep], lq[keep]
        later_of: dict[int, np.ndarray] = {}
        if len(li):
            o = np.argsort(li, kind="stable")
            li, lq = li[o], lq[o]
            starts = np.flatnonzero(np.r_[True, li[1:] != li[:-1]])
            for a, b in zip(starts, np.r_[starts[1:], len(li)]):
                later_of[int(li[a])] = lq[a:b]
        out: list[Residue] = []
        if not len(fi):
            return out
        o = np.argsort(fi, kind="stable")
        fi, zq = fi[o], zq[o]
        starts = np.flatnonzero(np.r_[True, fi[1:] != fi[:-1]])
        for a, b in zip(starts, np.r_[starts[1:], len(fi)]):
            i = int(fi[a])
            later = later_of.get(i, np.empty(0, dtype=np.int64))
            r = self._residue(fps[i], outer[zq[a:b]], inner[later])
            if r is not None:
                reach = sorted({int(own_o[q]) for q in zq[a:b] if shapely.intersects(outer[q], r)})
                out.append(Residue(i, r, reach))
        return out

    def change_ok(self, poses: np.ndarray, stand: tuple[float, float, float], *, at: int | None = None, replace: int | None = None) -> bool:
        """Would inserting ``stand`` before index ``at`` (or putting it in place of stand
        ``replace``) leave it on no dug ground and put no other stand newly on dug ground?"""
        if replace is not None:
            return self.first_ok(poses, stand, [], replace=replace) is not None
        return self.first_ok(poses, stand, [at]) is not None

    def first_ok(self, poses: np.ndarray, stand: tuple[float, float, float], ats: list[int], replace: int | None = None, fix: int | None = None) -> int | None:
        """The first of the insertion indices ``ats`` where :meth:`change_ok` holds (or,
        with ``replace``, that index if putting ``stand`` in place of the stand there is
        fine: it stands on no dug ground, or, with ``fix``, stand ``fix`` no longer
        does); None if none. No stand may come to stand on dug ground, nor on more of
        it than before.

        Only stands near it can change: its own footprint sees stands within reach, and
        a stand's verdict changes only if the new stand's zones touch its footprint, so
        the test runs on the stands within twice that of it."""
        x, y = float(stand[0]), float(stand[1])
        reach = self.machine.r_max + float(np.hypot(*self._fp[0])) + 2.0  # + a moved stand's shift
        d = np.hypot(poses[:, 0] - x, poses[:, 1] - y) if len(poses) else np.empty(0)
        if replace is not None:
            d[replace] = 0.0
        near = np.flatnonzero(d < 2 * reach)
        sub = poses[near]
        judged = [k for k, j in enumerate(near) if d[j] < reach]
        before = {r.index: r.geometry.area for r in self.residues(sub, only=judged)} if len(sub) > 1 else {}

        if replace is not None:
            me = int(np.flatnonzero(near == replace)[0])
            sub = sub.copy()
            sub[me] = stand
            after = {r.index: r.geometry.area for r in self.residues(sub, only=judged)}
            if fix is None:
                ok = me not in after and _no_worse(after, before)
            else:
                f = int(np.flatnonzero(near == fix)[0]) if fix in near else -1
                ok = f >= 0 and f not in after and _no_worse(after, before)
            return replace if ok else None
        one = np.asarray([stand], dtype=np.float64)
        for at in ats:
            own, others_ok = self._inserted(sub, near, judged, before, at, one)
            if own[0] == 0.0 and others_ok:
                return at
        return None

    def insertion(self, poses: np.ndarray, at: int, stands: list[tuple[float, float, float]]) -> tuple[list[float], bool]:
        """Inserting ``stands`` (in order) before index ``at``: the area of dug ground
        under each of them, and whether no other stand comes to stand on dug ground,
        nor on more of it than before. Local, as :meth:`first_ok`."""
        new = np.asarray(stands, dtype=np.float64).reshape(-1, 3)
        reach = self.machine.r_max + float(np.hypot(*self._fp[0])) + 2.0
        d = np.min(np.hypot(poses[:, None, 0] - new[None, :, 0], poses[:, None, 1] - new[None, :, 1]), axis=1) if len(poses) else np.empty(0)
        near = np.flatnonzero(d < 2 * reach)
        sub = poses[near]
        judged = [k for k, j in enumerate(near) if d[j] < reach]
        before = {r.index: r.geometry.area for r in self.residues(sub, only=judged)} if len(sub) > 1 else {}
        return self._inserted(sub, near, judged, before, at, new)

    def _inserted(self, sub, near, judged, before, at: int, new: np.ndarray) -> tuple[list[float], bool]:  # noqa: ANN001
        """:meth:`insertion` on the local stands ``sub`` (indices ``near``), whose
        ``judged`` ones had the residues ``before``."""
        me = int(np.searchsorted(near, at))
        trial = np.insert(sub, me, new, axis=0) if len(sub) else new
        m = len(new)
        shift = {k: k + m if k >= me else k for k in judged}
        after = {r.index: r.geometry.area for r in self.residues(trial, only=[*range(me, me + m), *shift.values()])}
        base = {shift[k]: a for k, a in before.items()}
        own = [after.pop(me + q, 0.0) for q in range(m)]
        return own, _no_worse(after, base)

    def removal_effect(self, poses: np.ndarray, drop: list[int]) -> tuple[bool, int]:
        """What removing the stands ``drop`` does: (no other stand comes to stand on dug
        ground, nor on more of it than before; the change in the number of stands on
        dug ground, the removed ones included). Removing a stand takes away dig zones
        that may have been the last to reach ground under an earlier stand. Local, as
        :meth:`first_ok`: only stands within reach of a removed one can change."""
        if not len(drop):
            return True, 0
        reach = self.machine.r_max + float(np.hypot(*self._fp[0])) + 2.0
        gone = poses[np.asarray(drop, dtype=np.int64)]
        d = np.min(np.hypot(poses[:, None, 0] - gone[None, :, 0], poses[:, None, 1] - gone[None, :, 1]), axis=1)
        near = np.flatnonzero(d < 2 * reach)
        sub = poses[near]
        keep = ~np.isin(near, drop)
        judged = [k for k, j in enumerate(near) if d[j] < reach and keep[k]]
        before = {r.index: r.geometry.area for r in self.residues(sub, only=judged + np.flatnonzero(~keep).tolist())}
        new_index = np.cumsum(keep) - 1  # index in the trial sequence of each kept stand
        trial = sub[keep]
        after = {r.index: r.geometry.area for r in self.residues(trial, only=[int(new_index[k]) for k in judged])} if len(trial) else {}
        base = {int(new_index[k]): a for k, a in before.items() if keep[k]}
        return _no_worse(after, base), len(after) - len(before)

    def first_reacher(self, poses: np.ndarray, stand: tuple[float, float, float]) -> int:
        """Index of the first stand whose dig zones (grown) reach dig ground under
        ``stand``'s footprint; ``len(poses)`` if none does."""
        fp = self.footprints(np.asarray([stand], dtype=np.float64))[0]
        x0, y0, x1, y1 = fp.bounds
        g = shapely.intersection(fp, shapely.clip_by_rect(self.dig, x0, y0, x1, y1))
        if g.is_empty or g.area == 0.0:
            return len(poses)
        reach = self.machine.r_max + float(np.hypot(*self._fp[0]))
        near = np.flatnonzero(np.hypot(poses[:, 0] - stand[0], poses[:, 1] - stand[1]) < reach + 1.0)
        if not len(near):
            return len(poses)
        z, own = self.zones(poses[near], True)
        hit = shapely.intersects(z, g)
        return int(near[own[hit]].min()) if hit.any() else len(poses)

    def undug(self, stand: tuple[float, float, float], target: BaseGeometry) -> BaseGeometry:
        """What of ``target`` the dig zones of ``stand`` do not surely reach (inner polygons)."""
        inner_s, _ = self.zones(np.asarray([stand], dtype=np.float64), False)
        return shapely.difference(target, shapely.union_all(inner_s))

    def negligible(self, g: BaseGeometry) -> bool:
        """Empty, or thinner than the tolerance everywhere."""
        return g.is_empty or shapely.buffer(g, -self.tolerance).is_empty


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
    area = residue.geometry.area
    left = [audit.undug(c, residue.geometry) for c in cands]
    full = [c for c, lf in zip(cands, left) if audit.negligible(lf)]
    gain = [area - lf.area for lf in left]
    part = [cands[k] for k in np.argsort(gain, kind="stable")[::-1] if gain[k] >= max(0.05, 0.1 * area) and not audit.negligible(left[k])]
    for c in full + part[:partial]:
        if audit.first_ok(poses, c, [at]) is not None:
            return at, [c]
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


__all__ = ["DugGroundAudit", "Residue", "closing_stand", "shifted_stand"]
