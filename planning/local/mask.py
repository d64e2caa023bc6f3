"""The excavation mask and the workspace of a base pose (paper §III-D-1).

:class:`SiteInputs` holds what does not change during the excavation: the original
surface, the target, the mask codes of ``site.tif`` (CONTRACTS §4: 0 outside, 1 dig,
2 permanent dump, 3 neutral, 4 no-go, 5 boundary, 6 no-dump) and the signed distance
to the permanent dump. :class:`Workspace` is one pose's view on a window around it:
the five zones (sectors of the machine profile) as cell masks, which cells soil may
land on, and the pose's dig patch.

Soil may land on outside (0), permanent dump (2) and neutral (3) ground; never on dig
cells (to dig or finished), no-go, boundary, no-dump, cells without elevation, the
pose's own stand nor the footprint or driving corridor of a pose still to come.
Neutral soil is temporary: it is moved on to a permanent dump once one is in reach.
With temporary dumping (the default, ``LocalPlannerConfig.temporary_dump``) soil may
also wait on dig ground a *later* pose digs, off every future stand and corridor
(:func:`later_dig`); that pose digs it again down to the design with its patch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import ndimage

from planning.local.plan_inputs import PoseInputs
from planning.workspace import points_in_zone
from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid
from sitemap.machine import MachineProfile

OUTSIDE, DIG, DUMP, NEUTRAL, NOGO, BOUNDARY, NODUMP = range(7)
SOIL_FREE_CODES = (DIG, NOGO, BOUNDARY, NODUMP)  # no soil may land here


@dataclass
class SiteInputs:
    grid: SiteGrid  # georeferencing only
    elevation0: np.ndarray  # float64, the surface before the excavation (NaN = no data)
    target: np.ndarray  # float64; equals elevation0 outside dig areas
    mask: np.ndarray  # int8 codes
    sdf: np.ndarray  # float64 signed distance to the permanent dump (m, negative inside; +inf if none)
    X: np.ndarray
    Y: np.ndarray

    @classmethod
    def from_grid(cls, grid: SiteGrid, source: str | None = None) -> SiteInputs:
        """From site.tif's layers; one-line errors naming ``source`` for what is missing."""
        for band in ("elevation", "excavation_mask"):
            if band not in grid:
                raise SitemapError(f"has no band '{band}'; run `sitemap layers` to make it", source)
        h0 = np.asarray(grid["elevation"], dtype=np.float64)
        mask = np.nan_to_num(np.asarray(grid["excavation_mask"], dtype=np.float64), nan=0.0).astype(np.int8)
        dig = (mask == DIG) & np.isfinite(h0)
        if "target_elevation" not in grid:
            if dig.any():
                raise SitemapError(
                    "has dig cells but no band 'target_elevation' (a dig area with no target); "
                    "run `sitemap layers` with a depth or elevation on every dig polygon",
                    source,
                )
            target = h0.copy()
        else:
            target = np.asarray(grid["target_elevation"], dtype=np.float64)
            no_target = dig & ~np.isfinite(target)
            if no_target.any():
                n = int(no_target.sum())
                r, c = np.argwhere(no_target)[0]
                x, y = grid.xy(np.array([r]), np.array([c]))
                raise SitemapError(f"{n} dig cell(s) have no target elevation (a dig area with no target), e.g. at ({x[0]:.2f}, {y[0]:.2f})", source)
        if "dump_sdf" in grid:
            sdf = np.asarray(grid["dump_sdf"], dtype=np.float64)
        else:
            sdf = signed_distance(mask == DUMP, grid.resolution)
        X, Y = grid.cell_centers()
        return cls(grid.like(), h0, target, mask, sdf, X, Y)

    @cached_property  # read per scoop: computed once (the layers do not change)
    def dig(self) -> np.ndarray:
        return (self.mask == DIG) & np.isfinite(self.elevation0)

    @cached_property
    def soil_allowed(self) -> np.ndarray:
        """Static part: cells soil may land on whatever the pose."""
        return np.isin(self.mask, (OUTSIDE, DUMP, NEUTRAL)) & np.isfinite(self.elevation0)


def signed_distance(inside: np.ndarray, resolution: float) -> np.ndarray:
    """Distance (m) to the edge of ``inside``, negative inside; +inf everywhere if it is empty."""
    if not inside.any():
        return np.full(inside.shape, np.inf)
    out = ndimage.distance_transform_edt(~inside) * resolution
    inn = ndimage.distance_transform_edt(inside) * resolution
    return np.where(inside, -inn, out)


@dataclass
class Workspace:
    """One base pose's workspace on a window ``(rows, cols)`` of the site grid."""

    index: int
    pose: tuple[float, float, float]
    rows: slice
    cols: slice
    zones: dict[str, np.ndarray]  # zone name -> cells in the sector (window)
    soil_allowed: np.ndarray  # window: soil may land here during this pose
    patch: np.ndarray  # window: dig cells this pose digs (its own and those left by earlier poses)
    permanent: np.ndarray  # window: permanent dump cells
    neutral: np.ndarray  # window: neutral ground (temporary dump)
    temporary: np.ndarray  # window: dig ground a later pose digs that may take soil for now (empty in strict mode)

    @property
    def window(self) -> tuple[slice, slice]:
        return self.rows, self.cols


def later_dig(site: SiteInputs, inputs: PoseInputs, i: int, pending: np.ndarray) -> np.ndarray:
    """Dig ground a later pose digs, off every future stand and corridor (whole grid)."""
    return site.dig & pending & (inputs.owner > i) & ~inputs.future_blocked(i)


def build_workspace(site: SiteInputs, inputs: PoseInputs, i: int, machine: MachineProfile, pending: np.ndarray, temporary: bool = False) -> Workspace:
    """The workspace of pose ``i``; ``pending``: grid of dig cells still above target + tolerance."""
    x, y, yaw = (float(v) for v in inputs.poses[i])
    reach = machine.r_max + 3.0  # the zones plus a deposit's spread
    g = site.grid
    rows, cols = g.shape
    (r0,), (c0,) = g.rowcol(np.array([x - reach]), np.array([y + reach]))
    (r1,), (c1,) = g.rowcol(np.array([x + reach]), np.array([y - reach]))
    rs = slice(int(np.clip(r0, 0, rows)), int(np.clip(r1 + 1, 0, rows)))
    cs = slice(int(np.clip(c0, 0, cols)), int(np.clip(c1 + 1, 0, cols)))
    X, Y = site.X[rs, cs], site.Y[rs, cs]
    zones = {z.name: points_in_zone(z, x, y, yaw, X, Y) for z in machine.zones}
    blocked = inputs.future_blocked(i)[rs, cs]
    allowed = site.soil_allowed[rs, cs] & ~blocked
    later = np.zeros(X.shape, dtype=bool)
    if temporary:
        later = later_dig(site, inputs, i, pending)[rs, cs]
        allowed |= later
    in_reach = np.zeros(X.shape, dtype=bool)
    for z in machine.zones:
        if z.dig:
            in_reach |= zones[z.name]
    own = inputs.owner[rs, cs]
    patch = pending[rs, cs] & in_reach & ~blocked & ((own == i) | ((own >= 0) & (own < i)))
    m = site.mask[rs, cs]
    return Workspace(i, (x, y, yaw), rs, cs, zones, allowed, patch, (m == DUMP) & allowed, (m == NEUTRAL) & allowed, later)


def zone_order(machine: MachineProfile) -> list[str]:
    """Dig zones, front first, then the lateral ones (by how far their centre is from straight ahead)."""
    dig = [z for z in machine.zones if z.dig]
    return [z.name for z in sorted(dig, key=lambda z: abs(0.5 * (z.angle_min + z.angle_max)))]


def zone_centre(machine: MachineProfile, name: str, pose: tuple[float, float, float]) -> tuple[float, float]:
    z = machine.zone(name)
    r, a = 0.5 * (z.r_min + z.r_max), 0.5 * (z.angle_min + z.angle_max) + pose[2]
    return pose[0] + r * math.cos(a), pose[1] + r * math.sin(a)
