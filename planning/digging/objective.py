"""The digging planner's objective (eq. 7): the volume a scoop started at (r, theta) would take.

The elevation window around a zone is cut out once; a call then costs a few
vectorised numpy passes over the cells near the candidate's radial line (cells
sorted by polar angle, so that band is one contiguous slice): well under 1 ms.
The model is exactly :func:`planning.soil.sweep_cut`, so the expected volume is
what :func:`planning.soil.apply_scoop` removes.
"""

from __future__ import annotations

import math

import numpy as np

from planning.soil import SoilState, Sweep
from planning.soil.sweep import sweep_cut, sweep_volume
from sitemap.errors import SitemapError
from sitemap.machine import MachineProfile, Zone


def check_zone(zone: Zone) -> None:
    """One-line error for a zone that cannot be searched (pydantic checks profiles on load,
    this catches hand-built or mutated ones)."""
    if not (zone.r_max > zone.r_min >= 0):
        raise SitemapError(f"zone {zone.name}: need r_in < r_out (got r_in {zone.r_min} m, r_out {zone.r_max} m)")
    if not zone.angle_max > zone.angle_min:
        raise SitemapError(f"zone {zone.name}: need theta_min < theta_max (got {zone.angle_min}, {zone.angle_max})")


class ScoopObjective:
    """Scooped volume (m3) of a scoop starting at machine-frame ``(r, theta)`` in ``zone``.

    ``pose``: base pose ``(x, y, yaw)`` in the site CRS. Raises :class:`SitemapError`
    if the zone lies outside the grid or its window has no elevation.
    """

    def __init__(self, state: SoilState, pose: tuple[float, float, float], zone: Zone, machine: MachineProfile) -> None:
        check_zone(zone)
        dp = machine.digging
        self.state, self.zone, self.machine = state, zone, machine
        self.pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        self.r_stop = max(zone.r_min, dp.r_self_collision)
        self.width, self.h_max, self.v_max = dp.bucket_width, dp.h_max, dp.v_max
        self.tan_pen = math.tan(dp.gamma_min)
        self.res = state.resolution
        # The entry may lie up to the penetration length beyond the zone's outer arc (within
        # the machine's reach): the edge then reaches h_max where the zone begins. Entering on
        # the arc at most, the ring a penetration length wide inside it is only ever cut by
        # the wedge (a cell 5 cm inside the arc loses 3 cm per scoop): after the bulk of a
        # zone is out, scoop after scoop would skim that ring for crumbs.
        self.r_entry = max(zone.r_max, min(zone.r_max + dp.h_max / self.tan_pen, machine.r_max))
        bx, by, yaw = self.pose
        # Window: the sector from the stop radius out, widened by the bucket's half-width.
        pad = 0.5 * self.width + 2 * self.res
        a = np.linspace(zone.angle_min, zone.angle_max, 33) + yaw
        rr = np.array([max(self.r_stop - pad, 0.0), self.r_entry + pad])
        xs = bx + np.outer(rr, np.cos(a)).ravel()
        ys = by + np.outer(rr, np.sin(a)).ravel()
        rs, cs = state.window(xs.min() - pad, ys.min() - pad, xs.max() + pad, ys.max() + pad)
        where = f"zone {zone.name} of base pose ({bx:.2f}, {by:.2f}, {yaw:.3f})"
        if rs.stop <= rs.start or cs.stop <= cs.start:
            raise SitemapError(f"{where} lies outside the grid")
        if not np.isfinite(state.elevation[rs, cs]).any():
            raise SitemapError(f"{where}: the elevation window has no data")
        self.rows, self.cols = rs, cs
        px, py = state.centers(rs, cs)
        avail = state.available_depth(rs, cs)
        keep = avail > 0  # cells with nothing to dig never add volume
        px, py, avail = px[keep] - bx, py[keep] - by, avail[keep]
        ang = np.arctan2(py, px) - yaw
        ang = (ang - zone.angle_min + math.pi) % (2 * math.pi) + zone.angle_min - math.pi
        order = np.argsort(ang, kind="stable")
        self._ang, self._px, self._py, self._avail = ang[order], px[order], py[order], avail[order]
        # Angular half-width of the band a drag can touch (its cells lie at radius >= r_stop - pad).
        rmin = max(self.r_stop - pad, 1e-6)
        self._band = math.asin(min(1.0, pad / rmin)) if pad < rmin else math.pi
        if zone.angle_max - zone.angle_min + 2 * self._band >= 2 * math.pi:
            self._band = math.pi
        self.evaluations = 0

    # -- geometry -------------------------------------------------------------------------
    def bounds(self) -> np.ndarray:
        """``[[r_min, r_entry], [theta_min, theta_max]]`` of the search (eq. 7's constraints;
        ``r_entry``: the zone's outer radius plus the penetration length, within the reach)."""
        return np.array([[self.zone.r_min, self.r_entry], [self.zone.angle_min, self.zone.angle_max]])

    def sweep(self, r: float, theta: float) -> Sweep:
        """The drag of a scoop started at ``(r, theta)``, in the site CRS."""
        bx, by, yaw = self.pose
        phi = yaw + theta
        return Sweep(
            bx + r * math.cos(phi),
            by + r * math.sin(phi),
            phi + math.pi,
            max(r - self.r_stop, 0.0),
            self.width,
            self.h_max,
            self.v_max,
            self.tan_pen,
        )

    def _band_slice(self, theta: float) -> slice:
        if self._band >= math.pi:
            return slice(0, len(self._ang))
        lo = np.searchsorted(self._ang, theta - self._band, side="left")
        hi = np.searchsorted(self._ang, theta + self._band, side="right")
        return slice(int(lo), int(hi))

    # -- evaluation -----------------------------------------------------------------------
    def __call__(self, r: float, theta: float) -> float:
        self.evaluations += 1
        length = r - self.r_stop
        if length <= 0:
            return 0.0
        b = self._band_slice(theta)
        phi = theta  # local frame: pose at the origin, angles relative to the heading rotated below
        yaw = self.pose[2]
        x0, y0 = r * math.cos(phi + yaw), r * math.sin(phi + yaw)
        return sweep_volume(
            self._px[b],
            self._py[b],
            self._avail[b],
            x0,
            y0,
            phi + yaw + math.pi,
            length,
            self.width,
            self.h_max,
            self.tan_pen,
            self.v_max,
            self.res,
        )

    def many(self, r: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Volumes of several candidates (each counts as one call)."""
        return np.array([self(float(a), float(b)) for a, b in zip(np.ravel(r), np.ravel(theta))])

    def drag_end(self, r: float, theta: float) -> float:
        """How far the drag of ``(r, theta)`` runs before the bucket is full (m); not counted as a call."""
        sw = self.sweep(r, theta)
        if sw.length <= 0:
            return 0.0
        b = self._band_slice(theta)
        bx, by, _ = self.pose
        local = Sweep(sw.x0 - bx, sw.y0 - by, sw.heading, sw.length, sw.width, sw.h_max, sw.v_max, sw.tan_pen)
        _, _, drag = sweep_cut(self._px[b], self._py[b], self._avail[b], local, self.res)
        return drag


def resolve_zone(machine: MachineProfile, zone: Zone | str) -> Zone:
    """The zone object for a name (one-line error naming the known zones)."""
    if isinstance(zone, Zone):
        check_zone(zone)
        return zone
    for z in machine.zones:
        if z.name == zone:
            check_zone(z)
            return z
    raise SitemapError(f"machine profile has no zone '{zone}' (has: {', '.join(z.name for z in machine.zones)})")
