"""The site's stand sequence after the θ search: every area's patterns in execution order, and its edits.

The final dig-order repairs (:func:`planning.coverage.dug_ground.audit_dug_ground`)
and the gap stands (:func:`planning.coverage.gap_stands.add_gap_stands`) work on the
whole sequence of all areas as one array of stands; :class:`StandSequence` keeps
that array and the pattern each stand belongs to in step through their edits.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from planning.config import PlannerConfig
from planning.coverage.closing import closing_pattern
from planning.coverage.collision import Blocker
from planning.coverage.corner_dp import pattern_poses, with_runs
from planning.coverage.dug_ground import shifted_stand
from planning.coverage.objective import weights_of
from planning.dig_order.exact import DugGroundAudit
from planning.workspace import footprint_polygon, pose_spacing
from sitemap.machine import MachineProfile


class StandSequence:
    """The stands of all areas in execution order (``poses``, N × 3; ``ends``: the
    index after each pattern, where a stand may be inserted), and its edits: a
    one-stand pattern inserted after a pattern end (closing and gap stands), a stand
    moved along its lane, stands dropped. An edit replaces the edited area's pattern
    list (the θ plans it was built from stay as the θ search left them);
    :meth:`plans` returns the θ plans with the edited pattern lists."""

    def __init__(self, machine: MachineProfile, config: PlannerConfig, plans, order, static: Blocker) -> None:
        self.machine, self.order, self.static = machine, order, static
        self._source = plans
        self.weights = weights_of(machine, config)
        self.patterns = {a: list(plans[a].dp.patterns) for a in order}  # each area's patterns, edited here
        self.terms = {a: dict(plans[a].terms) for a in order}  # eq. 3's terms, path length updated by the edits
        self.touched: set[int] = set()  # areas whose patterns changed
        self._build()

    def plans(self) -> list:
        """The θ plans of every area (None where unplanned), those of edited areas with
        the edited patterns and terms (new objects)."""
        out = list(self._source)
        for a in self.touched:
            tp = self._source[a]
            out[a] = dataclasses.replace(tp, dp=dataclasses.replace(tp.dp, patterns=list(self.patterns[a])), terms=dict(self.terms[a]))
        return out

    def _build(self) -> None:
        rows, ends, where = [], [], []
        n0 = 0
        for a in self.order:
            poses, owner = pattern_poses(self.patterns[a])
            rows.append(poses)
            for k in range(len(self.patterns[a])):
                ends.append(n0 + int(np.searchsorted(owner, k, side="right")))
                where.append((a, k))
            n0 += len(poses)
        self.poses = np.concatenate(rows) if rows else np.empty((0, 3))
        self.ends = np.asarray(ends, dtype=np.int64)
        self.where = where

    def free(self, cands: list[tuple[float, float, float]]) -> np.ndarray:
        """Which stands are clear of obstacles and no-drive ground (footprint with margin)."""
        if not cands:
            return np.zeros(0, dtype=bool)
        fps = np.array([footprint_polygon(self.machine, x, y, yaw, True) for x, y, yaw in cands], dtype=object)
        return ~self.static.hits(fps) if self.static else np.ones(len(cands), dtype=bool)

    def insert(self, at: int, stand: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """A one-stand pattern after the pattern ending at index ``at`` (the first such)."""
        x, y, yaw = stand
        a, k = self.where[int(np.flatnonzero(self.ends == at)[0])]
        pats = self.patterns[a]
        prev = pats[k].exit
        nxt = pats[k + 1].entry if k + 1 < len(pats) else None
        pats.insert(k + 1, closing_pattern(pats[k].cell, x, y, yaw, self.weights))
        extra = math.dist(prev, (x, y)) + (math.dist((x, y), nxt) - math.dist(prev, nxt) if nxt is not None else 0.0)
        self.terms[a]["path_length_m"] = self.terms[a].get("path_length_m", 0.0) + extra
        self.touched.add(a)
        self._build()
        return self.poses, self.ends

    def shift(self, audit: DugGroundAudit, i: int, fix: int | None = None) -> bool:
        """Move stand ``i`` along its lane, by up to half the pose spacing, off the dug
        ground under it - or, with ``fix``, so that it no longer reaches the dug ground
        under stand ``fix`` (:func:`shifted_stand`); True if it moved."""
        p = int(np.searchsorted(self.ends, i, side="right"))  # the pattern holding stand i
        a, k = self.where[p]
        pat = self.patterns[a][k]
        j = i - (int(self.ends[p - 1]) if p > 0 else 0)
        steps = np.arange(0.1, 0.5 * pose_spacing(self.machine) + 1e-9, 0.1)
        du = np.ravel(np.column_stack([steps, -steps]))  # nearest first
        for r in pat.runs:
            if j >= len(r.u):
                j -= len(r.u)
                continue
            # The lane axis (u) in the plane; a stand keeps its lane and heading.
            c, s = math.cos(pat.alpha), math.sin(pat.alpha)
            pick = shifted_stand(audit, self.poses, i, np.column_stack([du * c, du * s]), self.free, fix)
            if pick is None:
                return False
            u = np.array(r.u, dtype=np.float64)
            u[j] += float(du[pick])
            runs = [dataclasses.replace(q, u=u) if q is r else q for q in pat.runs]
            self.patterns[a][k] = dataclasses.replace(pat, runs=runs)  # path and area as before: a nudge
            self.touched.add(a)
            self._build()
            return True
        return False

    def drop(self, audit: DugGroundAudit, i: int, max_tries: int = 30) -> tuple[int, int, bool] | None:
        """The last resort for stand ``i`` on dug ground: drop it with the fewest
        neighbours of its lane run (or its whole pattern, if the area keeps another);
        the ground only they reached is left to the gap stands. A drop that puts no
        stand on dug ground is preferred (:meth:`DugGroundAudit.removal_effect`); else
        the one that leaves the fewest stands on dug ground, if fewer than before (the
        stands it exposes are repaired in turn, so the count only falls). Returns (first
        dropped index, count, whether other stands may now be on dug ground), or None."""
        p = int(np.searchsorted(self.ends, i, side="right"))
        a, k = self.where[p]
        pats = self.patterns[a]
        pat = pats[k]
        g0 = int(self.ends[p - 1]) if p > 0 else 0
        p0, j = g0, i - g0
        for r in pat.runs:
            if j < len(r.u):
                break
            j -= len(r.u)
            g0 += len(r.u)
        else:
            return None
        n, total = len(r.u), sum(len(q.u) for q in pat.runs)
        ranges = [(g0 + lo, g0 + lo + size) for size in range(1, n + 1) for lo in range(max(0, j - size + 1), min(j, n - size) + 1)]
        # Equal sizes: a run's ends first (the lane is shortened, not split).
        ranges.sort(key=lambda t: (t[1] - t[0], t[0] > g0 and t[1] < g0 + n))
        ranges = ranges[:max_tries]
        if len(pats) > 1 and total > n:
            ranges.append((p0, p0 + total))  # the whole pattern
        best: tuple[int, int, int, bool] | None = None  # (change, lo, hi, clean)
        for lo, hi in ranges:
            if hi - lo >= total and len(pats) == 1:
                continue  # an area keeps a pattern
            ok, change = audit.removal_effect(self.poses, list(range(lo, hi)))
            if ok:
                best = (change, lo, hi, True)
                break
            if change < 0 and (best is None or change < best[0]):
                best = (change, lo, hi, False)
        if best is None:
            return None
        _, lo, hi, clean = best
        self._remove(a, k, p0, lo, hi)
        return lo, hi - lo, not clean

    def _remove(self, a: int, k: int, p0: int, lo: int, hi: int) -> None:
        """Remove the stands ``lo:hi`` (sequence indices) of pattern ``k`` of area ``a``,
        which starts at index ``p0``; a pattern left without stands goes."""
        pats = self.patterns[a]
        pat = pats[k]
        runs, s0 = [], p0
        for r in pat.runs:
            idx = np.arange(s0, s0 + len(r.u))
            s0 += len(r.u)
            keep = (idx < lo) | (idx >= hi)
            if keep.all():
                runs.append(r)
            elif keep.any():
                runs.append(dataclasses.replace(r, u=np.asarray(r.u)[keep], covered=r.covered * keep.sum() / len(keep)))
        prev = pats[k - 1].exit if k > 0 else None
        nxt = pats[k + 1].entry if k + 1 < len(pats) else None

        def legs(q) -> float:  # noqa: ANN001 - Pattern or None
            if q is None:
                return math.dist(prev, nxt) if prev and nxt else 0.0
            return (math.dist(prev, q.entry) if prev else 0.0) + (math.dist(q.exit, nxt) if nxt else 0.0) + q.path_m

        new = with_runs(pat, runs, self.weights) if runs else None
        terms = self.terms[a]
        terms["path_length_m"] = terms.get("path_length_m", 0.0) + legs(new) - legs(pat)
        if new is None:
            del pats[k]
        else:
            pats[k] = new
        self.touched.add(a)
        self._build()


__all__ = ["StandSequence"]
