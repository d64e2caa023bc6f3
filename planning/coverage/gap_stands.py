"""Gap stands: extra stands, after every area is planned, for dig ground no dig zone reaches.

One sweep orientation per area leaves ground its lanes cannot reach: streets and
courtyards crossing the sweep obliquely, narrower than a stand is long across it;
passages between buildings the areas' cells skipped; lane ends against walls. A
stand still fits in most of them (the footprint with margin is narrower than it is
long), facing along the gap. This pass places such stands greedily over the whole
site, largest gain first:

* the unreached ground is a boolean raster; the ground a stand at every raster
  position would reach is its correlation with the dig zones' mask at each of
  ``yaws`` headings (FFT, one per heading), so every position is scored at once;
* the best-scoring stands that are free (obstacles, no-drive ground, with the
  safety margin) are tried at the pattern ends where they lengthen the path least
  and at the end of the sequence; one is kept where it stands on no dug ground and
  puts no other stand on dug ground (:meth:`DugGroundAudit.change_ok`);
* a stand is worth adding when it digs at least ``min_gain_m2`` (``c_n / c_a``: eq. 3
  prices a stand at ``c_n`` metres and a m² dug at ``c_a``).

Which positions to try and where to insert them is planner logic no library has;
the scoring is scipy's FFT correlation and the geometry shapely's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage
from scipy.signal import correlate
from shapely.geometry.base import BaseGeometry

from planning.dig_order.exact import DugGroundAudit
from planning.geometry.footprint import FootprintBox
from planning.workspace import points_in_dig_zones
from sitemap.machine import MachineProfile

Stand = tuple[float, float, float]


@dataclass
class GapConfig:
    sample_m: float = 0.25  # raster of the unreached ground
    step_m: float = 0.5  # stand positions tried (a multiple of sample_m)
    yaws: int = 16  # headings tried
    min_gain_m2: float = 2.0
    max_stands: int = 200
    tries: int = 12  # best free candidates tried per round (a third as many on dug ground)
    positions: int = 2  # pattern ends tried per candidate (and the sequence's end)


class _Raster:
    """The dig ground on a grid and which of it some stand's dig zones reach."""

    def __init__(self, machine: MachineProfile, dig: BaseGeometry, sample: float) -> None:
        x0, y0, x1, y1 = dig.bounds
        pad = machine.r_max + 1.0
        self.x0, self.y0, self.s = x0 - pad, y0 - pad, sample
        nx, ny = int(math.ceil((x1 - x0 + 2 * pad) / sample)), int(math.ceil((y1 - y0 + 2 * pad) / sample))
        gx, gy = self.centres(np.arange(nx), np.arange(ny))
        self.dig = shapely.contains_xy(dig, gx, gy)  # [iy, ix]
        self.todo = self.dig.copy()
        self.shape = self.dig.shape

    def burn(self, parts: np.ndarray) -> np.ndarray:
        """Raster of the cells whose centres ``parts`` (polygons) cover."""
        from affine import Affine
        from rasterio.features import rasterize

        if not len(parts):
            return np.zeros(self.shape, dtype=np.float32)
        # rasterio's rows run south; this raster's rows run north: flip.
        t = Affine(self.s, 0.0, self.x0, 0.0, -self.s, self.y0 + self.shape[0] * self.s)
        out = rasterize(((g, 1) for g in parts), out_shape=self.shape, transform=t, fill=0, all_touched=False, dtype="uint8")
        return out[::-1].astype(np.float32)

    def centres(self, ix: np.ndarray, iy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.meshgrid(self.x0 + (ix + 0.5) * self.s, self.y0 + (iy + 0.5) * self.s)

    def mark(self, machine: MachineProfile, stand: Stand) -> None:
        """Clear the ground the stand's dig zones reach."""
        x, y, yaw = stand
        r = machine.r_max + self.s
        ix0, iy0 = max(0, int((x - r - self.x0) / self.s)), max(0, int((y - r - self.y0) / self.s))
        ix1, iy1 = min(self.todo.shape[1], int((x + r - self.x0) / self.s) + 1), min(self.todo.shape[0], int((y + r - self.y0) / self.s) + 1)
        if ix1 <= ix0 or iy1 <= iy0:
            return
        gx, gy = self.centres(np.arange(ix0, ix1), np.arange(iy0, iy1))
        self.todo[iy0:iy1, ix0:ix1] &= ~points_in_dig_zones(machine, x, y, yaw, gx, gy)


def _kernels(machine: MachineProfile, sample: float, yaws: np.ndarray, shrink: float) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per heading, on the raster (odd size, centred on the stand): its dig zones; its
    footprint with the safety margin; its footprint without margin shrunk by ``shrink``
    (the ground it stands on, for the dug-ground test). Raster tests pick candidates;
    the exact tests (shapely, the audit) decide."""
    n = int(math.ceil(machine.r_max / sample)) + 1
    c = (np.arange(-n, n + 1)) * sample
    gx, gy = np.meshgrid(c, c)
    body = FootprintBox.of(machine, margin=True)
    ground = FootprintBox.of(machine, margin=False, grow=-shrink)
    zones, fps, under = [], [], []
    for a in yaws:
        zones.append(points_in_dig_zones(machine, 0.0, 0.0, float(a), gx, gy).astype(np.float32))
        fps.append(body.contains(0.0, 0.0, float(a), gx, gy).astype(np.float32))
        under.append(ground.contains(0.0, 0.0, float(a), gx, gy).astype(np.float32))
    return zones, fps, under


def add_gap_stands(
    machine: MachineProfile,
    dig: BaseGeometry,
    audit: DugGroundAudit,
    poses: np.ndarray,
    ends: np.ndarray,
    free: Callable[[list[Stand]], np.ndarray],
    insert: Callable[[int, Stand], tuple[np.ndarray, np.ndarray]],
    blocked: np.ndarray,
    cfg: GapConfig | None = None,
) -> int:
    """Add gap stands to the sequence ``poses`` (N × 3, execution order), inserting
    each with ``insert(at, stand)`` (which returns the new poses and pattern ends);
    ``ends`` are the indices after each pattern, where a stand may go; ``blocked``
    the polygons no footprint may touch (``free`` is the exact test). Returns the
    number of stands added."""
    # ~100 lines on purpose: per patch, the FFT scores of every position and heading
    # are computed once and the greedy placement loop works on those arrays in place.
    cfg = cfg or GapConfig()
    ras = _Raster(machine, dig, cfg.sample_m)
    for p in poses:
        ras.mark(machine, tuple(map(float, p)))
    yaws = np.arange(cfg.yaws) * (2 * math.pi / cfg.yaws)
    kernels, fp_kernels, under_kernels = _kernels(machine, cfg.sample_m, yaws, audit.shrink)
    half = kernels[0].shape[0] // 2
    wall = ras.burn(blocked)
    stride = max(1, int(round(cfg.step_m / cfg.sample_m)))
    min_pts = cfg.min_gain_m2 / cfg.sample_m**2
    added = 0
    failed: set[tuple[int, int, int, int]] = set()  # (patch, heading, row, col)
    labels, n = ndimage.label(ras.todo, structure=np.ones((3, 3)))
    sizes = ndimage.sum(ras.todo, labels, np.arange(1, n + 1))
    objects = ndimage.find_objects(labels)
    for k in np.argsort(-sizes):
        if sizes[k] < min_pts:
            break
        win = objects[k]
        # Headings along the patch too (a street or passage only slightly wider than
        # the footprint fits a stand only along it): its principal axis, both ways,
        # and across.
        iy, ix = np.nonzero(labels[win] == k + 1)
        phi = _principal_axis(ix, iy)
        w_yaws = np.concatenate([yaws, phi + np.arange(4) * (math.pi / 2)])
        w_kernels, w_fp, w_under = _kernels(machine, cfg.sample_m, w_yaws[len(yaws) :], audit.shrink)
        w_kernels, w_fp, w_under = kernels + w_kernels, fp_kernels + w_fp, under_kernels + w_under
        # Positions within reach of the patch: its bounding box grown by the kernel.
        r0, r1 = max(0, win[0].start - half), min(ras.shape[0], win[0].stop + half)
        c0, c1 = max(0, win[1].start - half), min(ras.shape[1], win[1].stop + half)
        w = wall[r0:r1, c0:c1]
        free_pos = np.stack([correlate(w, q, mode="same", method="fft") < 0.5 for q in w_fp]) if w.any() else None
        while added < cfg.max_stands:
            todo = ras.todo[r0:r1, c0:c1]
            if todo.sum() < min_pts:
                break
            gains = np.stack([correlate(todo.astype(np.float32), q, mode="same", method="fft") for q in w_kernels])
            good = np.zeros_like(gains, dtype=bool)
            good[:, ::stride, ::stride] = gains[:, ::stride, ::stride] >= min_pts - 0.5
            if free_pos is not None:
                good &= free_pos
            if not good.any():
                break
            # Stands on ground no dig zone reaches yet first: at the end of the sequence
            # nothing is dug after them, so they need nothing but that.
            reached = (ras.dig[r0:r1, c0:c1] & ~todo).astype(np.float32)
            clean = np.stack([correlate(reached, q, mode="same", method="fft") < 0.5 for q in w_under]) if reached.any() else np.ones_like(good)
            placed = False
            for mask, tries in ((clean, cfg.tries), (~clean, cfg.tries // 3)):
                kk, rr, cc = np.nonzero(good & mask)
                order = np.argsort(-gains[kk, rr, cc], kind="stable")
                cands, keys = [], []
                for q in order:
                    key = (int(k), int(kk[q]), int(rr[q]) + r0, int(cc[q]) + c0)
                    if key not in failed:
                        keys.append(key)
                        cands.append((ras.x0 + (key[3] + 0.5) * ras.s, ras.y0 + (key[2] + 0.5) * ras.s, float(w_yaws[key[1]])))
                    if len(cands) >= 4 * tries:
                        break
                ok = free(cands)
                tried = 0
                for key, c, f in zip(keys, cands, ok):
                    if f and tried >= tries:
                        break  # untried: it stays a candidate for the next round
                    failed.add(key)
                    if not f:
                        continue
                    tried += 1
                    first = audit.first_reacher(poses, c)
                    mid = [a for a in _positions(poses, ends, c, cfg.positions, first) if a != len(poses)]
                    at = audit.first_ok(poses, c, mid) if mid else None
                    if at is None and first == len(poses):
                        at = len(poses)  # at the end, a stand nothing reaches under is fine
                    if at is not None:
                        poses, ends = insert(at, c)
                        ras.mark(machine, c)
                        added += 1
                        placed = True
                        break
                if placed:
                    break
            if not placed:
                break
    return added


def _principal_axis(ix: np.ndarray, iy: np.ndarray) -> float:
    """Direction (rad) of the largest spread of the pixels (their principal axis)."""
    if len(ix) < 3:
        return 0.0
    c = np.cov(np.vstack([ix, iy]).astype(np.float64))
    _, v = np.linalg.eigh(c)
    return float(math.atan2(v[1, -1], v[0, -1]))


def _positions(poses: np.ndarray, ends: np.ndarray, stand: Stand, k: int, first: int) -> list[int]:
    """Where to try ``stand``: before ``first``, the first stand reaching under it (then
    the ground under it is dug later, by that stand); the pattern ends where it
    lengthens the path least; the end of the sequence."""
    if not len(poses):
        return [0]
    lead = [int(ends[ends <= first].max())] if first < len(poses) and (ends <= first).any() else []
    x, y = stand[0], stand[1]
    prev = poses[np.clip(ends - 1, 0, len(poses) - 1), :2]
    nxt = poses[np.clip(ends, 0, len(poses) - 1), :2]
    det = np.hypot(prev[:, 0] - x, prev[:, 1] - y) + np.hypot(nxt[:, 0] - x, nxt[:, 1] - y) - np.hypot(*(nxt - prev).T)
    det[ends >= len(poses)] = np.hypot(prev[ends >= len(poses), 0] - x, prev[ends >= len(poses), 1] - y)
    best = [int(ends[i]) for i in np.argsort(det, kind="stable")[:k]]
    tail = [len(poses)] if first >= len(poses) else []  # at the end only if nothing reaches under it
    return list(dict.fromkeys(lead + best + tail))


__all__ = ["GapConfig", "add_gap_stands"]
