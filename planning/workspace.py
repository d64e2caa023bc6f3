"""The local workspace around a base pose (paper Fig. 5) and the spacings it implies (Fig. 8).

Every number comes from :class:`sitemap.machine.MachineProfile`: the zones (annular
sectors around the cabin pivot, angles from the machine's forward axis) and the
footprint. Poses are ``(x, y, yaw)`` in the site CRS, yaw counter-clockwise from +x.

Spacings (derivation in ``docs/planner.md``):

* ``pose_spacing`` - the machine digs its front zone, then backs up by the zone's
  radial depth ``r_max - r_min``, so consecutive front zones tile the lane's axis
  without a gap.
* ``lane_spacing`` - the width across a lane that the union of the dig zones covers
  *whatever the alignment* of the poses along the lane relative to the ground: a
  lateral offset ``v`` is guaranteed iff the dig region's cross-section at ``v``
  holds a contiguous run at least ``pose_spacing`` long (then stepping by
  ``pose_spacing`` leaves no gap at that offset, for any phase). The guaranteed
  half-widths left and right of the lane add up to the lane spacing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from shapely import affinity
from shapely.geometry import LineString, Polygon, box
from shapely.ops import unary_union

from planning.geometry.footprint import FootprintBox
from planning.geometry.zones import sector_mask
from sitemap.machine import MachineProfile, Zone

__all__ = [
    "DigProfile",
    "dig_profile",
    "dig_zone_polygon",
    "footprint_polygon",
    "footprint_half_extents",
    "front_zone",
    "lane_spacing",
    "lateral_reach",
    "points_in_zone",
    "points_in_dig_zones",
    "pose_spacing",
    "workspace_polygons",
    "zone_polygon",
]


def _local_sector(zone: Zone, resolution: int) -> Polygon:
    """The zone in the machine frame (pivot at the origin, x forward)."""
    n = max(2, int(resolution))
    a = np.linspace(zone.angle_min, zone.angle_max, n + 1)
    outer = np.column_stack([zone.r_max * np.cos(a), zone.r_max * np.sin(a)])
    if zone.r_min > 0:
        inner = np.column_stack([zone.r_min * np.cos(a[::-1]), zone.r_min * np.sin(a[::-1])])
    else:
        inner = np.zeros((1, 2))
    return Polygon(np.vstack([outer, inner]))


def _place(geom, x: float, y: float, yaw: float):
    return affinity.translate(affinity.rotate(geom, yaw, origin=(0.0, 0.0), use_radians=True), x, y)


def zone_polygon(zone: Zone, x: float, y: float, yaw: float, resolution: int = 32) -> Polygon:
    """The annular sector of ``zone`` for a base pose, in world coordinates.

    ``resolution`` is the number of segments along each arc.
    """
    return _place(_local_sector(zone, resolution), x, y, yaw)


def workspace_polygons(machine: MachineProfile, x: float, y: float, yaw: float, resolution: int = 32) -> dict[str, Polygon]:
    """Zone name -> polygon for the base pose ``(x, y, yaw)``."""
    return {z.name: zone_polygon(z, x, y, yaw, resolution) for z in machine.zones}


def dig_zone_polygon(machine: MachineProfile, x: float, y: float, yaw: float, resolution: int = 32) -> Polygon:
    """Union of the zones the machine digs from (``dig=True``: front and front sides)."""
    parts = [zone_polygon(z, x, y, yaw, resolution) for z in machine.zones if z.dig]
    if not parts:
        raise ValueError("machine profile has no dig zone")
    # Adjacent sectors share an edge; a tiny buffer round trip welds them into one polygon.
    return unary_union(parts).buffer(1e-9).buffer(-1e-9)


def footprint_half_extents(machine: MachineProfile, margin: bool = True) -> tuple[float, float]:
    """Half length (along the forward axis) and half width of the footprint rectangle."""
    box = FootprintBox.of(machine, margin)
    return box.half_length, box.half_width


def footprint_polygon(machine: MachineProfile, x: float, y: float, yaw: float, margin: bool = True) -> Polygon:
    """The chassis rectangle (plus the safety margin on every side if ``margin``)."""
    hl, hw = footprint_half_extents(machine, margin)
    return _place(box(-hl, -hw, hl, hw), x, y, yaw)


def front_zone(machine: MachineProfile) -> Zone:
    """The zone named ``front``; else the dig zone straight ahead (angle 0)."""
    for z in machine.zones:
        if z.name == "front":
            return z
    for z in machine.zones:
        if z.dig and z.angle_min <= 0.0 <= z.angle_max:
            return z
    raise ValueError("machine profile has no front dig zone")


def pose_spacing(machine: MachineProfile) -> float:
    """Distance between base poses along a lane: the front zone's radial depth."""
    z = front_zone(machine)
    return float(z.r_max - z.r_min)


# -- the dig profile: what a lane of poses covers across its axis ----------------------------


@dataclass(frozen=True)
class DigProfile:
    """Cross-sections of the dig region at lateral offsets ``v`` (machine frame, left positive).

    ``lo[i]..hi[i]`` is the longest contiguous run of the dig zones along the forward
    axis at offset ``v[i]`` (NaN where there is none). ``guaranteed`` marks offsets
    whose run is at least ``pose_spacing`` long.
    """

    v: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    spacing: float

    @property
    def guaranteed(self) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return (self.hi - self.lo) >= self.spacing - 1e-9

    def half_widths(self) -> tuple[float, float]:
        """Guaranteed half-widths (right, left): the contiguous guaranteed offsets around v = 0."""
        g = self.guaranteed
        i0 = int(np.argmin(np.abs(self.v)))
        if not g[i0]:
            return 0.0, 0.0
        j = i0
        while j + 1 < len(g) and g[j + 1]:
            j += 1
        k = i0
        while k - 1 >= 0 and g[k - 1]:
            k -= 1
        return float(-self.v[k]), float(self.v[j])

    def within(self, w_right: float, w_left: float) -> np.ndarray:
        return (self.v >= -w_right - 1e-9) & (self.v <= w_left + 1e-9)


def _profile_key(machine: MachineProfile) -> str:
    return machine.model_dump_json(include={"zones", "footprint"})


@lru_cache(maxsize=32)
def _dig_profile_cached(key: str, step: float) -> DigProfile:
    machine = MachineProfile.model_validate_json(key)
    region = dig_zone_polygon(machine, 0.0, 0.0, 0.0, resolution=256)
    s = pose_spacing(machine)
    rmax = max(z.r_max for z in machine.zones if z.dig)
    v = np.arange(-math.floor(rmax / step), math.floor(rmax / step) + 1) * step
    lo = np.full(v.shape, np.nan)
    hi = np.full(v.shape, np.nan)
    for i, vi in enumerate(v):
        cut = region.intersection(LineString([(-rmax - 1, vi), (rmax + 1, vi)]))
        best = 0.0
        for seg in getattr(cut, "geoms", [cut]):
            if seg.is_empty or seg.geom_type != "LineString":
                continue
            xs = [c[0] for c in seg.coords]
            if max(xs) - min(xs) > best:
                best = max(xs) - min(xs)
                lo[i], hi[i] = min(xs), max(xs)
    return DigProfile(v=v, lo=lo, hi=hi, spacing=s)


def dig_profile(machine: MachineProfile, step: float = 0.05) -> DigProfile:
    """The dig region's cross-sections across the forward axis, sampled every ``step`` m."""
    return _dig_profile_cached(_profile_key(machine), float(step))


def lateral_reach(machine: MachineProfile) -> tuple[float, float]:
    """Guaranteed dig half-widths (right, left) of a lane of poses (see the module docstring)."""
    w_r, w_l = dig_profile(machine).half_widths()
    if w_r <= 0 or w_l <= 0:
        raise ValueError("dig zones leave a gap straight ahead at this pose spacing")
    return w_r, w_l


def lane_spacing(machine: MachineProfile) -> float:
    """Distance between neighbouring lanes: the width a lane covers whatever the alignment (Fig. 8)."""
    w_r, w_l = lateral_reach(machine)
    return w_r + w_l


# -- vectorised membership tests (coverage metrics, dig assignment) --------------------------


def points_in_zone(zone: Zone, x: float, y: float, yaw: float, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Which points ``(px, py)`` lie in ``zone`` of the pose ``(x, y, yaw)`` (exact sector test)."""
    dx = np.asarray(px, dtype=np.float64) - x
    dy = np.asarray(py, dtype=np.float64) - y
    return sector_mask(zone, np.hypot(dx, dy), np.arctan2(dy, dx) - yaw)


def points_in_dig_zones(machine: MachineProfile, x: float, y: float, yaw: float, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Which points lie in any dig zone of the pose."""
    out = np.zeros(np.shape(px), dtype=bool)
    for z in machine.zones:
        if z.dig:
            out |= points_in_zone(z, x, y, yaw, px, py)
    return out
