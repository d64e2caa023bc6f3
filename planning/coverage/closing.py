"""Closing stands: an extra stand after a cell whose lane ends on ground only earlier stands reach.

Where a lane ends against a wall, its last stand stands inside the area; no later
stand of the lane reaches the ground under it. If a stand of an earlier cell reaches
that ground (streets between buildings: neighbouring strips reach into each other),
the benchmark's exact reading (:class:`planning.dig_order.grid.DigOrderCheck`:
ground is dug by the last stand that reaches it) has the lane end standing on dug
ground. When the forward repair finds no other patterns, one more stand after that
cell, facing the ground from a free spot (obstacles, no-drive and dug ground
excluded), digs it after the lane end has left: it becomes the last stand to reach
it. Candidates ring the ground at the front zone's radii (or the front-side zones',
turned so the ground lies in one), nearest the lane end first; a candidate is kept only if it stands on no dug ground itself and the whole
sequence then has fewer points of dug ground under its stands.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from planning.coverage.corner_dp import Pattern, RunEval, _assemble, pattern_poses
from planning.coverage.lanes import LaneRun
from planning.dig_order.closing import choose_closing, ring_stands
from planning.dig_order.grid import UNREACHED, DigOrderCheck
from planning.geometry.footprint import FootprintBox
from planning.workspace import footprint_polygon, front_zone


def dug_under(check: DigOrderCheck, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per stand, how many grid points under it only earlier stands reach; and ``last``."""
    last = check.reach(poses)
    counts = np.zeros(len(poses), dtype=np.int64)
    for i, p in enumerate(poses):
        u = check.under(*p)
        if len(u):
            li = last[u]
            counts[i] = int(((li != UNREACHED) & (li < i)).sum())
    return counts, last


def closing_pattern(cell: int, x: float, y: float, yaw: float, weights) -> Pattern:
    """A one-stand pattern at (x, y) facing ``yaw`` (a lane of one pose, lane frame α = yaw − π)."""
    alpha = yaw - math.pi
    c, s = math.cos(alpha), math.sin(alpha)
    u, v = c * x + s * y, -s * x + c * y
    run = LaneRun(lane=0, direction=+1, v=v, u=np.array([u]))
    ev = RunEval(run=run, alpha=alpha, u=run.u)
    return _assemble(cell, "closing", alpha, [ev], False, -1, weights)


def add_closing_stands(ctx, patterns: list[Pattern], max_stands: int = 40, directions: int = 24) -> tuple[list[Pattern], int, float]:
    """``patterns`` with closing stands inserted; the stands still on dug ground; the
    extra transition length (m) the closing stands add."""
    check: DigOrderCheck = ctx.dig_check
    m = ctx.machine
    pats = list(patterns)
    extra = 0.0
    for _ in range(max_stands):
        poses, owner = pattern_poses(pats)
        counts, last = dug_under(check, poses)
        if not counts.any():
            return pats, 0, extra
        i = int(np.flatnonzero(counts)[0])
        u = check.under(*poses[i])
        g = u[(last[u] != UNREACHED) & (last[u] < i)]
        gx, gy = float(check.px[g].mean()), float(check.py[g].mean())
        k = int(owner[i])
        n_before = int((owner <= k).sum())  # the closing stand's index in the sequence
        # Candidates round the ground, those nearest the lane end first.
        cands = ring_stands(m, gx, gy, float(poses[i, 0]), float(poses[i, 1]), directions)
        fps = np.array([footprint_polygon(m, x, y, yaw, True) for x, y, yaw in cands], dtype=object)
        free = ~ctx.static.hits(fps)
        total = int(counts.sum())
        best = None
        for (x, y, yaw), ok in zip(cands, free):
            if not ok:
                continue
            trial = pats[: k + 1] + [closing_pattern(pats[k].cell, x, y, yaw, ctx.weights)] + pats[k + 1 :]
            tc, _ = dug_under(check, pattern_poses(trial)[0])
            if tc[n_before] == 0 and int(tc.sum()) < total and tc[i] < counts[i]:
                best, total, best_k = trial, int(tc.sum()), k
                if tc[i] == 0:
                    break
        if best is None:
            break
        a, c = best[best_k].exit, best[best_k + 1].entry
        extra += math.dist(a, c)
        if best_k + 2 < len(best):
            b = best[best_k + 2].entry
            extra += math.dist(c, b) - math.dist(a, b)
        pats = best
    poses, _ = pattern_poses(pats)
    return pats, int(check.violations(poses).sum()), extra


__all__ = ["add_closing_stands", "closing_pattern", "dug_under"]


def _clear_around(check: DigOrderCheck, m, last: np.ndarray, x: float, y: float, yaw: float, index: int, pad: float = 0.1) -> bool:
    """No ground reached before stand ``index`` under its chassis grown by ``pad``: an
    added stand keeps clear of dug ground by more than the grid's resolution (the
    benchmark rasterises on its own grid)."""
    box = FootprintBox.of(m, margin=False, grow=pad)
    idx = np.asarray(check.tree.query_ball_point((x, y), box.half_diagonal), dtype=np.int64)
    if not len(idx):
        return True
    li = last[idx[box.contains(x, y, yaw, check.px[idx], check.py[idx])]]
    return not ((li != UNREACHED) & (li < index)).any()


def add_coverage_stands(ctx, patterns: list[Pattern], max_stands: int = 12, directions: int = 12, max_positions: int = 3) -> tuple[list[Pattern], float, int]:
    """``patterns`` with extra stands that dig ground no dig zone reaches yet.

    Lane ends against walls leave the ground under the last stand undug (the stand
    must keep its margin from the wall). Each connected patch of unreached ground
    larger than ``c_n / c_a`` m² (a stand is worth it by eq. 3's weights when it
    digs at least that much) gets the candidate stand round it that reaches most of
    it, among those clear of obstacles that stand on no dug ground and leave every
    other stand off dug ground; it is inserted where it lengthens the path least.
    Returns the patterns, the extra transition length and the number of stands added.
    """
    # ~100 lines on purpose: the greedy loop scores, filters and places candidates
    # against one reach array it updates in place; the steps share a dozen locals.
    from scipy import ndimage

    from planning.workspace import points_in_dig_zones

    check: DigOrderCheck = ctx.dig_check
    m = ctx.machine
    w = ctx.weights
    if check.tree is None or w.c_a <= 0:
        return list(patterns), 0.0, 0
    sample = ctx.config.coverage_sample_m
    cell_m2 = sample * sample
    min_pts = max(1, int(math.ceil(w.c_n / w.c_a / cell_m2)))
    fz = front_zone(m)
    radii = (0.5 * (fz.r_min + fz.r_max), fz.r_min + 0.25, fz.r_max - 0.25)
    reach = max((z.angle_max for z in m.zones if z.dig), default=fz.angle_max)
    yaw_offsets = [0.0] + [s * f * reach for f in (0.35, 0.7) for s in (1, -1)]
    sides = [z for z in m.zones if z.dig and z is not fz]
    side_radii = tuple(np.linspace(max(z.r_min for z in sides) + 0.5, min(z.r_max for z in sides) - 0.5, 3)) if sides else radii
    ix = np.round((check.px - check.px.min()) / sample).astype(int)
    iy = np.round((check.py - check.py.min()) / sample).astype(int)
    pats = list(patterns)
    extra = 0.0
    added = 0
    failed: set[tuple[int, int]] = set()
    for _ in range(max_stands):
        poses, owner = pattern_poses(pats)
        last = check.reach(poses)
        max_under = np.full(len(check.px), -1, dtype=np.int64)  # the last stand on each point
        for i, p in enumerate(poses):
            max_under[check.under(*p)] = i
        todo = last == UNREACHED
        todo[check.n_grid :] = False  # patches on the grid only (boundary points would chain them)
        if todo.sum() < min_pts:
            break
        grid = np.zeros((ix.max() + 1, iy.max() + 1), dtype=bool)
        grid[ix[todo], iy[todo]] = True
        labels, n = ndimage.label(grid)
        lab = labels[ix, iy]
        sizes = np.bincount(lab[todo], minlength=n + 1)
        patches = [p for p in np.argsort(sizes)[::-1] if p > 0 and sizes[p] >= min_pts]
        placed = False
        for p in patches:
            sel = np.flatnonzero(todo & (lab == p))
            key = (int(ix[sel[0]]), int(iy[sel[0]]))
            if key in failed:
                continue
            gx, gy = float(check.px[sel].mean()), float(check.py[sel].mean())
            cands = []
            for yo in yaw_offsets:
                for d in np.arange(directions) * (2 * math.pi / directions):
                    for r in radii if abs(yo) < fz.angle_max else side_radii:
                        cx, cy = gx + r * math.cos(d), gy + r * math.sin(d)
                        cands.append((cx, cy, math.atan2(gy - cy, gx - cx) + yo))
            cands = np.asarray(cands)
            gain = np.array([int(points_in_dig_zones(m, x, y, yaw, check.px[sel], check.py[sel]).sum()) for x, y, yaw in cands])
            fps = np.array([footprint_polygon(m, x, y, yaw, True) for x, y, yaw in cands], dtype=object)
            ok = (gain >= min_pts) & ~ctx.static.hits(fps)
            done = False
            for c in np.flatnonzero(ok)[np.argsort(-gain[ok], kind="stable")][:8]:
                x, y, yaw = cands[c]
                # Where it lengthens the path least (after pattern k).
                ends = [pp.exit for pp in pats]
                nxt = [pp.entry for pp in pats[1:]] + [None]
                det = [math.dist(a, (x, y)) + (math.dist((x, y), b) - math.dist(a, b) if b is not None else 0.0) for a, b in zip(ends, nxt)]
                for k in np.argsort(det)[:max_positions]:
                    n_k = int((owner <= k).sum())  # its index in the sequence
                    # Valid iff it stands on no ground reached before it (with a grid's
                    # margin) and the ground it newly reaches is under no later stand
                    # (the plan is clean: nothing else changes).
                    r = np.concatenate(check._reach(x, y, yaw))
                    new = r[last[r] == UNREACHED]
                    if (max_under[new] >= n_k).any() or not _clear_around(check, m, last, x, y, yaw, n_k):
                        continue
                    trial = pats[: k + 1] + [closing_pattern(pats[k].cell, x, y, yaw, w)] + pats[k + 1 :]
                    # With a margin the first stand that maybe reaches a point counts:
                    # one inserted early can move that earlier, so the whole sequence is
                    # tested (only for candidates that pass the cheap tests above).
                    if check.margin > 0 and check.violations(pattern_poses(trial)[0]).any():
                        continue
                    pats, extra, added, done = trial, extra + det[k], added + 1, True
                    break
                if done:
                    break
            if done:
                placed = True
                break
            failed.add(key)
        if not placed:
            break
    return pats, extra, added


__all__ += ["add_coverage_stands"]


def close_pattern(ctx, last: np.ndarray, n0: int, cands: list[Pattern], max_bases: int = 4, max_stands: int = 6) -> tuple[Pattern, list[Pattern]] | None:
    """A pattern of ``cands`` and the closing stands after it that leave none of its
    stands on ground only earlier stands reach, appended to the ``n0`` stands whose
    reach is ``last``; None if no such pair is found.

    Used by the forward repair for a cell no pattern clears: the patterns with the
    fewest offending stands are tried (cheapest first among equals). Each closing
    stand is the free candidate round the first offending stand's dug ground that
    reaches the most offending ground, standing itself on none reached before it
    (with a grid's margin, :func:`_clear_around`). Appending stands cannot put an
    earlier stand on dug ground (a later reach only moves who digs last), so only the
    pattern's own stands and the closing stands need testing - cheap per candidate.
    """
    check: DigOrderCheck = ctx.dig_check
    if check.tree is None or not cands:
        return None
    scored = []
    for p in cands:
        if p.feasible:
            scored.append((int(check.appended_violations(last, pattern_poses([p])[0]).sum()), p.cost, len(scored), p))
    for _, _, _, p in sorted(scored, key=lambda t: t[:3])[:max_bases]:
        poses, _ = pattern_poses([p])
        seq = check.reach(poses, last, n0)
        closing: list[Pattern] = []
        for _ in range(max_stands + 1):
            bad = np.zeros(len(check.px), dtype=bool)  # ground under the pattern reached only before its stand
            first = -1
            for i, q in enumerate(poses):
                u = check.under(*q)
                if len(u):
                    li = seq[u]
                    b = u[(li != UNREACHED) & (li < n0 + i)]
                    if len(b):
                        bad[b] = True
                        if first < 0:
                            first, g = i, b
            if first < 0:
                return p, closing
            if len(closing) == max_stands:
                break
            cand = ring_stands(ctx.machine, float(check.px[g].mean()), float(check.py[g].mean()), *poses[first, :2])
            fps = np.array([footprint_polygon(ctx.machine, x, y, yaw, True) for x, y, yaw in cand], dtype=object)
            cand = [c for c, ok in zip(cand, ~ctx.static.hits(fps)) if ok]
            index = n0 + len(poses) + len(closing)  # the closing stand's number in the sequence
            # The shared rule (planning.dig_order.closing) on the grid: amounts in grid points.
            gain = [int(bad[check.reached(*c)].sum()) for c in cand]
            total = int(bad.sum())
            clear = functools.partial(_clear_around, check, ctx.machine, seq, index=index)
            k = choose_closing(cand, [n == total for n in gain], gain, lambda c, clear=clear: clear(*c), min_gain=1)
            if k is None:
                break
            best = cand[k]
            check.mark(seq, *best, index)
            closing.append(closing_pattern(p.cell, *best, ctx.weights))
    return None


__all__ += ["close_pattern"]
