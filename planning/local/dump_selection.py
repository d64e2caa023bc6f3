"""Where the bucket's soil goes: dump-zone choice (eq. 6), dump points (eq. 8) and the spill check.

:class:`DumpSelection` holds the :class:`planning.local.planner.LocalPlanner` methods
that pick and check a dump; it uses the planner's site, machine, config and pose state.
"""

from __future__ import annotations

import math

import numpy as np
from affine import Affine

from planning.digging import air_motion
from planning.local.dumping import DumpOption, dirt_height, dump_options
from planning.local.state import Action
from planning.soil import SoilState, apply_dump, settle
from sitemap.errors import SitemapError
from sitemap.grid import SiteGrid

RETRY_CLEARANCE = 1.0  # m added to the clearance when no first-choice dump point passes the spill check
SPILL_TOLERANCE = 1e-3  # m: a trial dump raising a forbidden cell above its lowest so far by more is rejected
SPILL_NOISE = 1e-6  # m: what a dump may add to a forbidden cell already over the budget (rounding of the relaxation)


class DumpSelection:
    """Dump choice for the local planner (mixed into :class:`planning.local.planner.LocalPlanner`)."""

    def _has_room(
        self, elevation: np.ndarray, x_dig: tuple[float, float], permanent_only: bool = False, points: bool = False, extra: float = 0.0
    ) -> list[DumpOption]:
        p = self.pose
        ws = p.ws
        rs, cs = ws.window
        names = [n for n in self._dump_zone_names() if n not in p.zones or self._zone_done_for_dump(n)]
        zones = ws.zones
        if ws.temporary.any():
            # A dig zone still digging takes soil on the temporary ground in it (dig ground of a
            # later pose, never this pose's patch): the centre stands of a lane wider than twice
            # the reach have no other ground within reach until their front sides are dug.
            busy = [n for n in self.order if n not in names]
            zones = dict(ws.zones, **{n: ws.zones[n] & ws.temporary for n in busy})
            names = names + busy
        return dump_options(
            X=self.site.X[rs, cs],
            Y=self.site.Y[rs, cs],
            zones=zones,
            names=names,
            allowed=ws.soil_allowed,
            dirt=dirt_height(elevation[rs, cs], self.site.elevation0[rs, cs]),
            sdf=self._dest,
            x_dig=x_dig,
            resolution=self.site.grid.resolution,
            bucket_width=self.machine.digging.bucket_width,
            r_max=self.machine.r_max,
            repose_deg=self.config.soil.repose_angle_deg,
            config=self.config,
            only=ws.permanent if permanent_only else None,
            n_points=self.config.dump_attempts if points else 0,
            clear=self._clear,
            clearance=self._need + extra,
        )

    def _dump_zone_names(self) -> list[str]:
        """Dump zones, and dig zones whose digging at this pose is over (the front sides "dig, or
        dump earlier soil"; a front zone with nothing to dig takes soil the same way)."""
        extra = [n for n in self.order if n not in self.dump_zones]
        return [n for n in self.dump_zones + extra if n in self.dump_zones or self._zone_done_for_dump(n)]

    def _zone_done_for_dump(self, name: str) -> bool:
        """A dig zone takes soil only once its digging at this pose is over."""
        p = self.pose
        z = p.zones.get(name)
        if z is None or z.cells == 0:
            return True
        i = self.order.index(name)
        return z.ended is not None or i < p.zone_i

    def _dump(self, elevation: np.ndarray) -> Action:
        p = self.pose
        scoop = p.last_scoop
        x_dig = scoop.end[:2] if scoop is not None else p.ws.pose[:2]
        vol = p.loaded
        # Eq. 8's best points lie where the usable ground ends more often than not (they are
        # the latest-dug or nearest ground); when none of them takes the soil without a spill,
        # the points are sought again a metre further inside the usable ground.
        for extra in (0.0, RETRY_CLEARANCE):
            for opt in self._has_room(elevation, x_dig, permanent_only=p.loaded_rehandle, points=True, extra=extra):
                for x, y in opt.points:
                    heading = math.atan2(y - p.ws.pose[1], x - p.ws.pose[0])
                    if self._trial_dump_ok(elevation, x, y, heading, vol):
                        a = self._dump_action(elevation, opt.zone, (x, y), heading, vol)
                        a.deposit = self._trial
                        return a
        # No point takes the soil without a spill: the pose ends and the bucket's soil goes back
        # into its own cut (the ground as it was before the dig).
        p.corner.append("no_dump_zone_with_room")
        p.phase = "done"
        pt = scoop.start[:2] if scoop is not None else p.ws.pose[:2]
        heading = math.atan2(pt[1] - p.ws.pose[1], pt[0] - p.ws.pose[0])
        a = self._dump_action(elevation, scoop.zone if scoop else None, pt, heading, vol)
        a.reason = "returned into its cut: no dump zone with room"
        a.deposit = self._undo
        return a

    def _dump_action(self, elevation: np.ndarray, zone: str | None, pt: tuple[float, float], heading: float, vol: float) -> Action:
        p = self.pose
        motion = None
        if p.last_scoop is not None:
            view = SoilState(self.site.grid, elevation, self._tv, self._loose)
            motion = air_motion(view, p.ws.pose, p.last_scoop.end, pt, self.machine)
            p.bucket = tuple(float(v) for v in motion.waypoints[-1])
        p.loaded = 0.0
        dur = (motion.duration_s if motion else 0.0) + self.config.dump_time_s
        return Action(
            "dump",
            p.ws.index,
            zone,
            point=(float(pt[0]), float(pt[1])),
            heading=float(heading),
            volume_m3=float(vol),
            motion=motion,
            duration_s=dur,
            rehandle=p.loaded_rehandle,
        )

    def _trial_dump_ok(self, elevation: np.ndarray, x: float, y: float, heading: float, vol: float) -> bool:
        """Simulate the dump on a copy of its neighbourhood: no soil may reach a forbidden cell."""
        cfg = self.config.soil
        reach = cfg.dump_truncate_sigma * max(cfg.dump_sigma_along, cfg.dump_sigma_across) + 0.5 * self.machine.digging.bucket_width + 2.0
        g = self.site.grid
        rows, cols = g.shape
        (r0,), (c0,) = g.rowcol(np.array([x - reach]), np.array([y + reach]))
        (r1,), (c1,) = g.rowcol(np.array([x + reach]), np.array([y - reach]))
        rs = slice(int(np.clip(r0, 0, rows)), int(np.clip(r1 + 1, 0, rows)))
        cs = slice(int(np.clip(c0, 0, cols)), int(np.clip(c1 + 1, 0, cols)))
        sub_grid = SiteGrid(g.crs, g.transform @ Affine.translation(cs.start, rs.start), (rs.stop - rs.start, cs.stop - cs.start))
        h = elevation[rs, cs]
        sub = SoilState(sub_grid, h.copy(), np.full(h.shape, np.inf), dirt_height(h, self.site.elevation0[rs, cs]))
        forbidden = ~self._allowed[rs, cs]
        # Soil already steeper than the slope here (a pile the cut undercut outside the last
        # dig's window) slides whatever the dump does: settle it first, so the dump is judged
        # only by the change it causes. What slid is part of the result.
        settle(sub, slice(None), slice(None), cfg)
        before = sub.elevation.copy()
        try:
            apply_dump(sub, x, y, heading, vol, self.machine.digging.bucket_width, cfg, keep_off=forbidden)
        except SitemapError:
            return False
        self._trial = (rs, cs, sub.elevation, sub.loose)
        return not np.any(self._spills(rs, cs, before, sub.elevation) & forbidden)

    def _spills(self, rs: slice, cs: slice, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """Cells of the window ``(rs, cs)`` where a dump that turned ``before`` into ``after`` spills.

        A cell takes at most ``SPILL_TOLERANCE`` above its lowest surface so far (the original
        ground off the dig area) over all dumps, so Gaussian tails cannot add up; a cell over
        that budget already (soil slid there from an undercut pile) may take none: a dump adding
        more than ``SPILL_NOISE`` to it spills. A patch cell of this pose with soil on it (the
        temporary soil of an earlier pose, dug with it) is judged against its surface now."""
        floor = self._floor[rs, cs]
        with np.errstate(invalid="ignore"):
            carries = self._patch[rs, cs] & (before - floor > SPILL_TOLERANCE)
            base = np.where(carries, before, floor)
            over = np.where(np.isfinite(before), after - base, 0.0) > SPILL_TOLERANCE
            adds = np.where(np.isfinite(before), after - before, 0.0) > SPILL_NOISE
        return over & adds
