"""Global feasibility of the soil's destination, checked by ``sitemap plan`` before planning.

Soil dug from an area must land somewhere the machine can reach: permanent dump (2),
neutral (3) or unconstrained outside ground (0). No-dump (6), boundary (5), no-go (4)
and dig (1) cells are unavailable. For every connected dig area this looks at the
ground within ``2 R_max`` of it (a stand within reach of the area's edge reaches that
far with a dump zone) and fails when none of it may take soil, naming the area and
the constraints that cover its surroundings - or when that ground cannot hold the
area's cut: at most ``CAPACITY_HEIGHT_M`` of soil on average over it (a pile of
``max_pile_height`` 1.5 m with its repose slopes holds about half of its footprint
times its height).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from planning.local.mask import BOUNDARY, DIG, DUMP, NEUTRAL, NODUMP, NOGO, OUTSIDE
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile

NAMES = {NODUMP: "no-dump", BOUNDARY: "boundary", NOGO: "no-go", DIG: "dig"}
CAPACITY_HEIGHT_M = 0.75  # mean soil height the ground beside a pit can take (half the 1.5 m pile height)


@dataclass
class DumpRoomProblem:
    area: int  # 1-based label of the connected dig area
    centroid: tuple[float, float]
    cut_m3: float
    message: str


def dump_room_problems(grid: SiteGrid, machine: MachineProfile) -> list[DumpRoomProblem]:
    """Dig areas with no ground to dump on within reach (empty list: feasible)."""
    mask = np.nan_to_num(np.asarray(grid["excavation_mask"], dtype=np.float64), nan=0.0).astype(np.int8)
    h = np.asarray(grid["elevation"], dtype=np.float64) if "elevation" in grid else np.zeros(grid.shape)
    t = np.asarray(grid["target_elevation"], dtype=np.float64) if "target_elevation" in grid else h
    dig = mask == DIG
    labels, n = ndimage.label(dig)
    if n == 0:
        return []
    takes = np.isin(mask, (OUTSIDE, DUMP, NEUTRAL)) & np.isfinite(h)
    res = grid.resolution
    reach = 2.0 * machine.r_max
    dist, (ri, ci) = ndimage.distance_transform_edt(~dig, return_indices=True)
    near = (dist * res <= reach) & ~dig
    owner = labels[ri, ci]  # the dig area each surrounding cell is nearest to
    X, Y = grid.cell_centers()
    out = []
    with np.errstate(invalid="ignore"):
        depth = np.where(dig & np.isfinite(t), np.maximum(h - t, 0.0), 0.0)
    for k in range(1, n + 1):
        ring = near & (owner == k)
        cells = labels == k
        cx, cy = float(X[cells].mean()), float(Y[cells].mean())
        cut = float(depth[cells].sum() * res * res)
        if ring.any() and (takes & ring).any():
            room = float((takes & ring).sum() * res * res * CAPACITY_HEIGHT_M)
            if room < cut:
                msg = (
                    f"dig area {k} at ({cx:.1f}, {cy:.1f}), {cut:.1f} m3 to cut, has ground to dump on within {reach:.1f} m "
                    f"for about {room:.1f} m3 only ({CAPACITY_HEIGHT_M} m of soil on average over {room / CAPACITY_HEIGHT_M:.0f} m2)"
                )
                out.append(DumpRoomProblem(k, (cx, cy), cut, msg))
            continue
        codes = mask[ring]
        parts = [f"{NAMES.get(c, str(c))} {np.mean(codes == c):.0%}" for c in (NODUMP, BOUNDARY, NOGO) if np.any(codes == c)]
        if not ring.any() or not np.isfinite(h[ring]).any():
            parts.append("no elevation data")
        msg = (
            f"dig area {k} at ({cx:.1f}, {cy:.1f}), {cut:.1f} m3 to cut, has no ground to dump on within {reach:.1f} m "
            f"(no permanent dump, neutral or unconstrained ground; surroundings: {', '.join(parts) or 'none'})"
        )
        out.append(DumpRoomProblem(k, (cx, cy), cut, msg))
    return out
