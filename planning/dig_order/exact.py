"""The exact evaluation of the dig-order predicate (:mod:`planning.dig_order`) in the plane.

Stand ``i`` is on dug ground iff

    R_i = F_i ∩ D ∩ (∪_{j<i} Z_j) \\ (∪_{k>i} Z_k)  ≠ ∅

with ``F_i`` its footprint (no safety margin, shrunk by ``shrink``), ``D`` the dig
ground and ``Z_j`` the dig zones of stand ``j``. A grid cannot see a sliver thinner
than its spacing, and a benchmark's raster (or the ground itself) may; this module
evaluates ``R_i`` with polygons: earlier stands' zones as polygons that contain the
exact annular sectors, later stands' as polygons they contain, so a stand that
passes passes on every sampling of the ground, down to ``tolerance`` (residues
thinner than that are float noise along shared edges). The planner runs it on the
finished sequence of all areas (the final verdict); its local forms
(:meth:`DugGroundAudit.first_ok`, :meth:`DugGroundAudit.insertion`,
:meth:`DugGroundAudit.removal_effect`) judge one edit of a sequence.

:meth:`DugGroundAudit.patches` gives every stand's dig patch - the dig ground it is
the last stand to reach - with the same polygons, so the dug-before region of a stand
(the union of the earlier stands' patches) and ``R_i`` agree.

No geometry library offers "last reacher" regions; the set algebra is shapely's.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planning.geometry.footprint import FootprintBox
from planning.geometry.zones import place_ring, sector_ring
from sitemap.machine import MachineProfile


def _no_worse(after: dict[int, float], before: dict[int, float]) -> bool:
    """Every stand on dug ground ``after`` a change (index -> area) was on as much before."""
    return all(k in before and a <= before[k] * (1 + 1e-9) + 1e-12 for k, a in after.items())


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
        self._outer = [sector_ring(z, segments, True, eps) for z in zones]
        self._inner = [sector_ring(z, segments, False, eps) for z in zones]
        self.box = FootprintBox.of(machine, margin=False, grow=-shrink, floor=1e-3)  # the ground a stand stands on
        hl, hw = self.box.half_length, self.box.half_width
        self._fp = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        self._cache: dict[str, OrderedDict[tuple[float, float, float], list]] = {}
        self.max_cached = 20_000  # poses per kind: ~60 kB of polygons each, unbounded they filled a city window's memory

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
        cache = self._cache.setdefault(kind, OrderedDict())
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        keys = [tuple(p) for p in poses.tolist()]
        if not keys:
            return np.empty(0, dtype=object)
        uniq = list(dict.fromkeys(keys))
        missing = [k for k in uniq if k not in cache]
        have = {k: cache[k] for k in uniq if k in cache}
        if missing:
            arr = np.asarray(missing, dtype=np.float64)
            placed = [place_ring(r, arr) for r in rings]
            for j, k in enumerate(missing):
                have[k] = [pl[j] for pl in placed]
        for k in uniq:  # most recently used last; the oldest go beyond max_cached
            cache[k] = have[k]
            cache.move_to_end(k)
        while len(cache) > self.max_cached:
            cache.popitem(last=False)
        out = np.empty(len(rings) * len(keys), dtype=object)
        for r in range(len(rings)):
            out[r * len(keys) : (r + 1) * len(keys)] = [have[k][r] for k in keys]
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
        if only is not None and 4 * len(set(only)) < len(poses):
            return self._local_residues(poses, sorted(set(only)))
        return self._residues(poses, only)

    def _residues(self, poses: np.ndarray, only: list[int] | None) -> list[Residue]:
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

    def _local_residues(self, poses: np.ndarray, only: list[int]) -> list[Residue]:
        """:meth:`residues` of a few stands, judged among the stands within reach of
        them only (a zone further away cannot meet their footprints): the final audit
        asks stand by stand, and the trees over the whole sequence made that quadratic."""
        from scipy.spatial import cKDTree

        reach = self.machine.r_max + float(np.hypot(*self._fp[0])) + 1.0
        hits = cKDTree(poses[:, :2]).query_ball_point(poses[only, :2], reach)
        near = np.unique(np.concatenate([np.asarray(h, dtype=np.int64) for h in hits] + [np.asarray(only, dtype=np.int64)]))
        local = self._residues(poses[near], np.searchsorted(near, only).tolist()) if len(near) > 1 else []
        return [Residue(int(near[r.index]), r.geometry, [int(near[j]) for j in r.reachers]) for r in local]

    def patches(self, poses: np.ndarray) -> list[BaseGeometry]:
        """Per stand of ``poses`` (N × 3, execution order) its dig patch: the dig ground
        its zones reach (grown polygons) and no later stand's surely do (shrunk ones),
        ``D ∩ Z_i \\ ∪_{k>i} Z_k`` - empty where it is thinner than the tolerance. The
        union of the patches before stand ``i`` is the ground dug before it; its
        footprint meets that union exactly where :meth:`residues` finds ``R_i``."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n = len(poses)
        if n == 0:
            return []
        outer, _ = self.zones(poses, True)
        inner, own_i = self.zones(poses, False)
        reach = np.array([shapely.union_all(outer[i::n]) for i in range(n)], dtype=object)  # zone-major: pose i's zones
        qi, qz = shapely.STRtree(inner).query(reach, predicate="intersects")
        keep = own_i[qz] > qi
        later: dict[int, list[int]] = {}
        for i, z in zip(qi[keep].tolist(), qz[keep].tolist()):
            later.setdefault(i, []).append(z)
        out = []
        for i in range(n):
            x0, y0, x1, y1 = reach[i].bounds
            g = shapely.intersection(reach[i], shapely.clip_by_rect(self.dig, x0, y0, x1, y1))
            if i in later and not g.is_empty:
                g = shapely.difference(g, shapely.union_all(inner[later[i]]))
            out.append(_polygonal(g) if not self.negligible(g) else shapely.Polygon())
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


def _polygonal(g: BaseGeometry) -> BaseGeometry:
    """The polygon parts of an overlay result (a Polygon or MultiPolygon)."""
    if g.geom_type in ("Polygon", "MultiPolygon"):
        return g
    parts = [p for p in shapely.get_parts(g) if p.geom_type == "Polygon" and not p.is_empty]
    parts += [q for p in shapely.get_parts(g) if p.geom_type == "MultiPolygon" for q in p.geoms]
    return parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)


__all__ = ["DugGroundAudit", "Residue"]
