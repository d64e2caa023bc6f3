"""Step 5a: zig-zag lanes in a cell and the base poses along them.

Work happens in a *lane frame*: the cell rotated by −α so lanes run along +u (x)
and are stacked across v (y). A lane traversed with ``direction = +1`` is driven
towards +u, backwards, so the machine faces −u (and vice versa).

Lanes: ``n = ceil(W / lane_spacing)`` lanes across a cell of width W, evenly spaced
by ``W / n`` (≤ lane_spacing), each owning a band of that width: the band lies
inside the guaranteed dig width of its lane, and the outer lanes stand
``W / 2n`` from the cell's sides, clear of the neighbours.

Poses: for every lateral sample of a lane's band, the dig profile (see
:mod:`planning.workspace`) says which stretch along the lane a pose covers; the
last pose is as far as needed to reach the far edge at every sample (no further:
that end sticks out of the cell), the others at ``pose_spacing`` before it, the
first one reaching the near edge. The coverage of a run between two stands is
computed the same way, so pulling in a blocked end stand costs exactly the area
it leaves undug.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon

from planning.workspace import DigProfile

MIN_SHIFT = 0.5  # m: smaller sideways shifts are not worth another candidate
SHIFT_SAFETY = 0.05  # m kept inside the guaranteed dig width when shifting


def to_lane_frame(geom, alpha: float):
    return affinity.rotate(geom, -alpha, origin=(0.0, 0.0), use_radians=True)


def lane_to_world(u: np.ndarray, v: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(alpha), math.sin(alpha)
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    return c * u - s * v, s * u + c * v


@dataclass
class LaneRun:
    """One lane driven in one direction: its poses and what they cover."""

    lane: int  # index across the cell, 0 on the −v side
    direction: int  # +1 driven towards +u (machine faces −u), −1 towards −u
    v: float  # lateral position of the lane axis
    u: np.ndarray  # pose positions along the axis, in driving order
    # lateral samples of the band: cross-section [xl, xh] of the cell, its true length, profile reach
    xl: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    xh: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    fill: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # true length / (xh − xl)
    lo: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    hi: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    dv: float = 0.0
    band: tuple[float, float] = (0.0, 0.0)

    @property
    def yaw(self) -> float:
        """Heading in the lane frame: facing against the driving direction."""
        return math.pi if self.direction > 0 else 0.0

    def covered(self, first: float | None = None, last: float | None = None) -> float:
        """Area (m²) of the cell's band dug by stands from ``first`` to ``last`` along the lane
        (default: the run's own first and last pose), at most ``pose_spacing`` apart."""
        if len(self.u) == 0:
            return 0.0
        a = float(self.u[0]) if first is None else first
        b = float(self.u[-1]) if last is None else last
        if self.direction > 0:  # covers [p − hi, p − lo] for each pose, poses increasing
            start = np.maximum(self.xl, a - self.hi)
            end = np.minimum(self.xh, b - self.lo)
        else:  # covers [p + lo, p + hi], poses decreasing
            start = np.maximum(self.xl, b + self.lo)
            end = np.minimum(self.xh, a + self.hi)
        length = np.clip(end - start, 0.0, None) * self.fill
        return float(np.nansum(length) * self.dv)


@dataclass
class CellLanes:
    """The lanes of one cell for one lane direction α, each with both driving directions."""

    alpha: float
    cell_lane: Polygon  # the cell in the lane frame
    spacing: float  # actual lane spacing used (≤ lane_spacing)
    runs: list[tuple[LaneRun, LaneRun]]  # per lane: (direction +1, direction −1)
    shift: float = 0.0  # sideways shift of all lanes off the bands' centres

    @property
    def n_lanes(self) -> int:
        return len(self.runs)


def _edges(poly: Polygon) -> np.ndarray:
    rings = [np.asarray(poly.exterior.coords)] + [np.asarray(r.coords) for r in poly.interiors]
    return np.vstack([np.hstack([r[:-1], r[1:]]) for r in rings])  # (E, 4): x1 y1 x2 y2


def cross_sections(poly: Polygon, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each y: min and max x of the polygon's horizontal cross-section and its true length.

    Computed from the edges directly (even-odd crossings, half-open in y so a vertex
    counts once): one numpy pass instead of one shapely overlay per line.
    """
    e = _edges(poly)
    x1, y1, x2, y2 = e[:, 0], e[:, 1], e[:, 2], e[:, 3]
    y = np.asarray(ys, dtype=np.float64)[:, None]
    lo_y, hi_y = np.minimum(y1, y2), np.maximum(y1, y2)
    cross = (y >= lo_y) & (y < hi_y)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (y - y1) / (y2 - y1)
        xs = np.where(cross, x1 + t * (x2 - x1), np.inf)
    xs.sort(axis=1)
    k = cross.sum(axis=1)
    xl = np.where(k > 0, xs[:, 0], np.nan)
    last = np.take_along_axis(xs, np.clip(k - 1, 0, None)[:, None], axis=1)[:, 0]
    xh = np.where(k > 0, last, np.nan)
    n_pairs = xs.shape[1] // 2
    if n_pairs:
        a, b = xs[:, 0 : 2 * n_pairs : 2], xs[:, 1 : 2 * n_pairs : 2]
        with np.errstate(invalid="ignore"):
            seg = np.where(np.isfinite(a) & np.isfinite(b), b - a, 0.0)
        length = seg.sum(axis=1)
    else:
        length = np.zeros(len(y))
    return xl, xh, length


def _poses(a: float, b: float, step: float) -> np.ndarray:
    """Increasing positions with p0 ≤ a and p_last ≥ b at ``step``.

    The last pose sits exactly at ``b`` and the slack goes to the start: the far end
    is where a lane sticks out of its cell (into neighbours or beyond the area), the
    start pose stands inside the cell anyway.
    """
    if b <= a:
        return np.array([b])
    n = int(math.ceil((b - a) / step - 1e-9)) + 1
    return b - step * np.arange(n)[::-1]


def _samples(p: Polygon, lane_spacing: float, sample: float) -> tuple[float, int, float, float, np.ndarray]:
    """The lateral sampling of a cell in its lane frame: (v of its −v edge, number of
    lanes, their spacing, the sample step dv, the sample positions)."""
    _, ymin, _, ymax = p.bounds
    width = ymax - ymin
    n = max(1, int(math.ceil(width / lane_spacing - 1e-9)))
    m = max(n, int(math.ceil(width / sample)))
    dv = width / m
    return ymin, n, width / n, dv, ymin + (np.arange(m) + 0.5) * dv


@dataclass(frozen=True)
class LaneFrame:
    """A cell in the frame of lane direction α, with its lateral samples and their
    cross-sections: what the lanes along α need whatever their sideways shift (the
    shifts of :func:`cell_lanes` differ in v only; one frame serves them all)."""

    cell_lane: Polygon  # the cell in the lane frame
    ymin: float
    n: int  # lanes
    spacing: float
    dv: float
    ys: np.ndarray  # sample positions across the cell
    xl: np.ndarray
    xh: np.ndarray
    length: np.ndarray  # true length of each cross-section

    @property
    def sampled_area(self) -> float:
        """The sum of the cross-sections times dv: at least what any pattern of these lanes
        covers (their bands are disjoint, a run covers at most each cross-section)."""
        return float(np.nansum(self.length) * self.dv)


def lane_frame(cell: Polygon, alpha: float, lane_spacing: float, sample: float) -> LaneFrame:
    p = to_lane_frame(cell, alpha)
    ymin, n, sp, dv, ys = _samples(p, lane_spacing, sample)
    xl, xh, length = cross_sections(p, ys)
    return LaneFrame(p, ymin, n, sp, dv, ys, xl, xh, length)


def cell_lanes(
    cell: Polygon, alpha: float, profile: DigProfile, lane_spacing: float, sample: float, side: float = 0, frame: LaneFrame | None = None
) -> CellLanes | None:
    """Lanes along direction α (rad, in the cell's frame) covering ``cell``.

    ``side`` = ±1 shifts all lanes sideways (towards ±v) as far as their bands stay
    within the guaranteed dig width: in a cell narrower than a lane (a strip along a
    wall, a ring round a building) the machine can then stand beside the cell
    instead of on it; ±0.5 half as far (the full shift can put the stands off the
    map while no shift puts them on the wall). None if that shift would be under
    ``MIN_SHIFT``. ``frame``: the cell's :func:`lane_frame` for α, if at hand.
    """
    f = frame if frame is not None else lane_frame(cell, alpha, lane_spacing, sample)
    p, ymin, n, sp, dv, ys = f.cell_lane, f.ymin, f.n, f.spacing, f.dv, f.ys
    shift = 0.0
    if side:
        room = lane_spacing / 2 - sp / 2 - SHIFT_SAFETY
        if abs(side) * room < MIN_SHIFT:
            return None
        shift = side * room
    xl, xh, length = f.xl, f.xh, f.length
    with np.errstate(invalid="ignore", divide="ignore"):
        fill = np.where(xh - xl > 1e-9, length / (xh - xl), 0.0)
    ok = np.isfinite(xl) & np.isfinite(xh)
    runs = []
    for k in range(n):
        v = ymin + sp * (k + 0.5) + shift
        sel = ok & (ys >= ymin + sp * k) & (ys < ymin + sp * (k + 1))
        if k == n - 1:
            sel |= ok & (ys >= ymin + sp * k)
        lat = ys[sel] - v
        pair = []
        for d in (+1, -1):
            left = -lat if d > 0 else lat  # machine-left offset of each sample
            lo = np.interp(left, profile.v, profile.lo)
            hi = np.interp(left, profile.v, profile.hi)
            if d > 0:
                a = float(np.min(xl[sel] + hi)) if sel.any() else 0.0
                b = float(np.max(xh[sel] + lo)) if sel.any() else 0.0
                u = _poses(a, b, profile.spacing)
            else:  # mirror u -> −u and reuse the increasing construction
                a = float(np.min(-xh[sel] + hi)) if sel.any() else 0.0
                b = float(np.max(-xl[sel] + lo)) if sel.any() else 0.0
                u = -_poses(a, b, profile.spacing)
            pair.append(
                LaneRun(lane=k, direction=d, v=v, u=u, xl=xl[sel], xh=xh[sel], fill=fill[sel], lo=lo, hi=hi, dv=dv, band=(ymin + sp * k, ymin + sp * (k + 1)))
            )
        runs.append((pair[0], pair[1]))
    return CellLanes(alpha=alpha, cell_lane=p, spacing=sp, runs=runs, shift=shift)


__all__ = ["CellLanes", "LaneFrame", "LaneRun", "cell_lanes", "cross_sections", "lane_frame", "lane_to_world", "to_lane_frame"]
