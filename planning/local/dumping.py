"""Where the soil goes: the dump zone (eq. 6) and the dump point (eq. 8), paper §III-D-2.

Eq. 6 ranks the dump zones of a pose by

    J_zone = mean_{x in zone} SDF(x) + alpha * (|x_dig - x_zone| / R_max)^2

(SDF: signed distance to the nearest permanent dump, negative inside, from
``scipy.ndimage.distance_transform_edt``; ``x_zone`` the centroid of the zone's
usable cells). The distance is divided by the machine's reach so both terms are in
metres of the same order (the paper leaves the scale open). Eq. 8 picks the point
of the chosen zone minimising

    J_point(x) = alpha_d * (F * d)(x) + beta * SDF(x) + gamma * |x - x_dig|

with ``d`` the dirt height (dumped soil above the original surface) and ``F`` the
bucket footprint's box filter (``scipy.ndimage.uniform_filter``). A usable cell lies
in the zone, may take soil (:mod:`planning.local.mask`), keeps ``deposit_clearance``
plus the pile's repose spread from every cell that may not, and carries less than
``max_pile_height`` of dumped soil under the bucket.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from planning.local.config import LocalPlannerConfig


@dataclass
class DumpOption:
    zone: str
    cost: float  # eq. 6
    points: list[tuple[float, float]] = field(default_factory=list)  # eq. 8 order, best first
    point_costs: list[float] = field(default_factory=list)


def dirt_height(elevation: np.ndarray, elevation0: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        d = elevation - elevation0
    return np.where(np.isfinite(d), np.maximum(d, 0.0), 0.0)


def dump_options(
    *,
    X: np.ndarray,
    Y: np.ndarray,
    zones: dict[str, np.ndarray],
    names: list[str],
    allowed: np.ndarray,
    dirt: np.ndarray,
    sdf: np.ndarray,
    x_dig: tuple[float, float],
    resolution: float,
    bucket_width: float,
    r_max: float,
    repose_deg: float,
    config: LocalPlannerConfig,
    only: np.ndarray | None = None,
    n_points: int = 6,
    clear: np.ndarray | None = None,
    clearance: np.ndarray | float | None = None,
) -> list[DumpOption]:
    """Dump zones among ``names`` with room, cheapest first (eq. 6), each with its best points (eq. 8).

    All arrays are one window of the site grid. ``only`` restricts the usable cells
    (e.g. to the permanent dump when soil is re-handled). ``sdf`` is the destination
    term of both equations (the planner passes the SDF to the permanent dump, and its
    temporary-ground cost on dig ground a later pose digs); ``clearance`` (default
    ``config.deposit_clearance``) the distance a dump point keeps, per cell or one value.
    """
    k = max(1, int(round(bucket_width / resolution)))
    fd = ndimage.uniform_filter(dirt, size=k, mode="nearest")
    if clear is None:  # distance (m) from each cell to the nearest cell soil may not reach
        clear = ndimage.distance_transform_edt(allowed) * resolution
    spread = fd / math.tan(math.radians(repose_deg))
    need = config.deposit_clearance if clearance is None else clearance
    usable = allowed & (clear >= need + spread) & (fd <= config.max_pile_height)
    if only is not None:
        usable &= only
    s = np.where(np.isfinite(sdf), sdf, 0.0)
    out: list[DumpOption] = []
    j8 = None
    for name in names:
        cells = zones[name] & usable
        if not cells.any():
            continue
        xs, ys, ss = X[cells], Y[cells], s[cells]
        cx, cy = float(xs.mean()), float(ys.mean())
        j6 = float(ss.mean()) + config.alpha_zone * (math.hypot(cx - x_dig[0], cy - x_dig[1]) / r_max) ** 2
        if n_points <= 0:
            out.append(DumpOption(name, j6))
            continue
        j8 = config.alpha_d * fd[cells] + config.beta * ss + config.gamma * np.hypot(xs - x_dig[0], ys - x_dig[1])
        order = np.argsort(j8, kind="stable")
        pts: list[tuple[float, float]] = []
        costs: list[float] = []
        for f in order:  # best points at least a bucket width apart, so a retry lands elsewhere
            px, py = float(xs[f]), float(ys[f])
            if all(math.hypot(px - a, py - b) >= bucket_width for a, b in pts):
                pts.append((px, py))
                costs.append(float(j8[f]))
                if len(pts) >= n_points:
                    break
        out.append(DumpOption(name, j6, pts, costs))
    out.sort(key=lambda o: o.cost)
    return out
