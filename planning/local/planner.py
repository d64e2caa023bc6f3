"""The local excavation planner as an online object and the paper's state machine (§III-D, §IV-C).

:class:`LocalPlanner` takes the machine's live elevation grid (the site grid's shape)
and the index of the base pose it stands at, and returns the next :class:`Action`:

* ``scoop`` - a dig (a :class:`planning.digging.Scoop` from the digging planner),
* ``refine`` - a grading sweep (also a ``Scoop``),
* ``dump`` - where the bucket's soil goes (zone by eq. 6, point by eq. 8),
* ``done`` - the pose is finished, with the reason.

Per pose the state machine runs: initialise the workspace -> (check workspace -> find
dig point -> dig -> dump)* over the front zone, then the lateral zones -> refinement ->
(re-handle neutral soil) -> done. Corner cases end a zone or the pose with a named
reason, never silently: ``no_dump_zone_with_room``, ``no_scoop_removes_soil`` (K
scoops in a row below ``min_scoop_volume``), ``max_cycles``; ground of the patch still
above target is left to the next pose that reaches it and counted.

The offline command (``sitemap excavate``) drives the same object over a soil
simulation (:func:`planning.local.simulate.excavate`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from planning.digging import Scoop, approach_motion, grading_sweeps, plan_scoop
from planning.local.config import LocalPlannerConfig
from planning.local.dump_selection import SPILL_TOLERANCE, DumpSelection
from planning.local.dumping import dirt_height
from planning.local.mask import SiteInputs, Workspace, build_workspace, later_dig, zone_order
from planning.local.plan_inputs import PoseInputs
from planning.local.state import REASONS, Action, PoseState, ZoneLog
from planning.soil import SoilState
from sitemap.errors import SitemapError
from sitemap.machine import MachineProfile

__all__ = ["REASONS", "SPILL_TOLERANCE", "Action", "LocalPlanner", "PoseState", "ZoneLog"]


class LocalPlanner(DumpSelection):
    """Next action at a base pose from the live elevation grid.

    ``site``: the static inputs of site.tif; ``inputs``: the plan's poses and patches
    (:mod:`planning.local.plan_inputs`). ``seed`` drives the digging planner; each
    scoop's seed is derived from it, the pose and the cycle, and recorded on the scoop.
    """

    def __init__(self, site: SiteInputs, inputs: PoseInputs, machine: MachineProfile, config: LocalPlannerConfig | None = None, seed: int = 0) -> None:
        self.site, self.inputs, self.machine = site, inputs, machine
        self.config = config or LocalPlannerConfig()
        self.seed = int(seed)
        self.order = zone_order(machine)
        self.dump_zones = [z.name for z in machine.zones if z.dump]
        self._tv = np.full(site.grid.shape, np.nan)  # target as the digging planner sees it: NaN = do not dig
        self._loose = np.zeros(site.grid.shape)
        self.pose: PoseState | None = None
        self._allowed: np.ndarray | None = None
        self._patch = np.zeros(site.grid.shape, dtype=bool)  # this pose's dig patch (whole grid)
        self._floor = site.elevation0.copy()  # lowest surface seen per cell (cut cells go down, never up)

    # -- helpers -------------------------------------------------------------------------
    def pending(self, elevation: np.ndarray, window: tuple[slice, slice] = (slice(None), slice(None))) -> np.ndarray:
        """Dig cells still above target + tolerance (whole grid, or the cells of ``window``)."""
        rs, cs = window
        with np.errstate(invalid="ignore"):
            return self.site.dig[rs, cs] & (elevation[rs, cs] - self.site.target[rs, cs] > self.config.dig_tolerance)

    def _view(self, elevation: np.ndarray, diggable: np.ndarray, target: np.ndarray | None = None) -> SoilState:
        """A soil state sharing ``elevation`` whose target lets the digging planner cut only ``diggable`` (window)."""
        ws = self.pose.ws
        rs, cs = ws.window
        t = self.site.target[rs, cs] if target is None else target
        self._tv[rs, cs] = np.where(diggable, t, np.nan)
        self._loose[rs, cs] = dirt_height(elevation[rs, cs], self.site.elevation0[rs, cs])
        return SoilState(self.site.grid, elevation, self._tv, self._loose)

    def _seed(self, i: int, cycle: int) -> int:
        # a retry after a scoop without progress samples afresh
        return int(np.random.SeedSequence([self.seed, i, cycle, self.pose.no_progress]).generate_state(1)[0])

    def _zone_stats(self, elevation: np.ndarray, name: str) -> tuple[float, float, int]:
        """(fraction of the zone's patch cells > zone_off_threshold above target, volume left m3, cells)."""
        p = self.pose
        rs, cs = p.ws.window
        cells = p.patch0 & p.ws.zones[name]
        n = int(cells.sum())
        if n == 0:
            return 0.0, 0.0, 0
        with np.errstate(invalid="ignore"):
            d = (elevation[rs, cs] - self.site.target[rs, cs])[cells]
        d = np.where(np.isfinite(d), d, 0.0)
        off = float(np.mean(d > self.config.zone_off_threshold))
        return off, float(np.maximum(d, 0).sum() * self.site.grid.resolution**2), n

    def zone_complete(self, elevation: np.ndarray, name: str) -> bool:
        """The paper's completion criteria for a dig zone (both must hold)."""
        off, left, n = self._zone_stats(elevation, name)
        if n == 0:
            return True
        v0 = self.pose.volume0.get(name, 0.0)
        return off < self.config.zone_cells_off_fraction and (v0 <= 0 or left < self.config.zone_volume_left_fraction * v0)

    # -- pose life cycle -----------------------------------------------------------------
    def begin_pose(self, i: int, elevation: np.ndarray) -> Workspace:
        """Initialise the workspace of pose ``i`` on the current elevation."""
        if not 0 <= i < len(self.inputs.poses):
            raise SitemapError(f"base pose {i} is not in the plan (it has {len(self.inputs.poses)})")
        if self.pose is not None:
            rs, cs = self.pose.ws.window
            self._tv[rs, cs] = np.nan
        pending = self.pending(elevation)
        ws = build_workspace(self.site, self.inputs, i, self.machine, pending, self.config.temporary_dump)
        self._allowed = self.site.soil_allowed & ~self.inputs.future_blocked(i)
        if self.config.temporary_dump:
            self._allowed |= later_dig(self.site, self.inputs, i, pending)
        rs, cs = ws.window
        self._patch = np.zeros(self.site.grid.shape, dtype=bool)
        self._patch[rs, cs] = ws.patch
        self._clear = ndimage.distance_transform_edt(ws.soil_allowed) * self.site.grid.resolution
        if ws.temporary.any() and self.config.temporary_runout:
            self._clear = self._runout_clear(ws, elevation, pending)
        self._dest, self._need = self._destination(ws)
        with np.errstate(invalid="ignore"):
            d = np.where(ws.patch, elevation[rs, cs] - self.site.target[rs, cs], 0.0)
        a = self.site.grid.resolution**2
        vol0 = {}
        zones = {}
        for name in self.order:
            cells = ws.patch & ws.zones[name]
            vol0[name] = float(np.maximum(d[cells], 0).sum() * a)
            zones[name] = ZoneLog(name, "dig", int(cells.sum()), vol0[name])
        self.pose = PoseState(ws, ws.patch.copy(), vol0, zones)
        if not ws.patch.any():
            self.pose.phase = "rehandle" if self.config.rehandle else "done"
            self.pose.corner.append("nothing_to_dig")
        return ws

    def _runout_clear(self, ws: Workspace, elevation: np.ndarray, pending: np.ndarray) -> np.ndarray:
        """The clearance term of the dump points with the run-out of a pile once the ground
        beside it is dug: a temporary cell of pose ``j`` keeps from the pending dig ground that
        this and the poses before ``j`` dig as if that ground stood at its target already (its
        depth / tan(repose) nearer), so no pile there is undercut and slides into a dug patch.
        (Ground off the dig area keeps only its clearance: the same run-out from all pending
        dig ground left the paper pit's poses 1-5 without a dump point in reach.)"""
        rs, cs = ws.window
        own = self.inputs.owner[rs, cs]
        res = self.site.grid.resolution
        with np.errstate(invalid="ignore"):
            depth = np.where(pending[rs, cs], elevation[rs, cs] - self.site.target[rs, cs], 0.0)
        slope = np.tan(np.radians(self.config.soil.repose_angle_deg))
        clear = self._clear.copy()
        if self.config.temporary_edge:
            # Off the dig area's edge too: the lateral zones reach an edge strip only with small
            # corner scoops, and a pile left there is never dug again.
            edge = ndimage.distance_transform_edt(self.site.dig[rs, cs]) * res
            clear = np.where(ws.temporary, np.minimum(clear, edge), clear)
        earlier = pending[rs, cs] & ((own >= ws.index) | ws.patch)
        for j in np.unique(own[ws.temporary]):
            low = earlier & (own < j)
            if not low.any():
                continue
            d, (ri, ci) = ndimage.distance_transform_edt(~low, return_indices=True)
            cells = ws.temporary & (own == j)
            runout = d * res - depth[ri, ci] / slope
            clear[cells] = np.minimum(clear[cells], runout[cells])
        return clear

    def _destination(self, ws: Workspace) -> tuple[np.ndarray, np.ndarray | float]:
        """Eq. 6/8's destination term and the clearance per cell of the window.

        Off the dig area: the SDF to the nearest permanent dump. On temporary ground (dig
        ground a later pose digs) the soil moves again, so its distance to the permanent
        dump now says nothing: ``temporary_cost_m`` (any ground where soil stays comes
        first) plus ``temporary_pose_cost_m`` per pose before the cell is dug (the later
        the digger, the further the soil has come and the fewer times it is handled)."""
        cfg = self.config
        rs, cs = ws.window
        sdf = self.site.sdf[rs, cs]
        dest = np.where(np.isfinite(sdf), sdf, 0.0)
        if not ws.temporary.any():
            return dest, cfg.deposit_clearance
        own = self.inputs.owner[rs, cs]
        last = len(self.inputs.poses) - 1
        dest = np.where(ws.temporary, cfg.temporary_cost_m + cfg.temporary_pose_cost_m * (last - own), dest)
        need = np.where(ws.temporary, cfg.temporary_clearance, cfg.deposit_clearance)
        return dest, need

    def next_action(self, elevation: np.ndarray, pose_index: int | None = None, bucket_volume_m3: float | None = None) -> Action:
        """The next action at pose ``pose_index`` (default: the current one) on the live ``elevation``.

        ``bucket_volume_m3``: what the last dig actually holds, if measured (default:
        the digging planner's expected volume).
        """
        if elevation.shape != self.site.grid.shape:
            raise SitemapError(f"elevation grid has shape {elevation.shape}, the site grid is {self.site.grid.shape}")
        if pose_index is not None and (self.pose is None or self.pose.ws.index != pose_index):
            self.begin_pose(pose_index, elevation)
        if self.pose is None:
            raise SitemapError("no base pose started: pass pose_index")
        p = self.pose
        rs, cs = p.ws.window
        np.fmin(self._floor[rs, cs], elevation[rs, cs], out=self._floor[rs, cs])
        if bucket_volume_m3 is not None:
            p.loaded = float(bucket_volume_m3)
        if p.loaded > 0:
            return self._dump(elevation)
        if p.cycles >= self.config.max_cycles_per_pose and p.phase != "done":
            p.corner.append("max_cycles")
            p.phase = "done"
        while True:
            if p.phase == "dig":
                a = self._dig(elevation)
            elif p.phase == "refine":
                a = self._refine(elevation)
            elif p.phase == "rehandle":
                a = self._rehandle(elevation)
            else:
                return self._done(elevation)
            if a is not None:
                return a

    def executed(self, volume_m3: float) -> None:
        """Tell the planner what the last dig really removed (the offline simulation does)."""
        if self.pose is not None and self.pose.loaded > 0:
            self.pose.loaded = float(volume_m3)

    # -- phases ----------------------------------------------------------------------------

    def _scoop_action(self, elevation: np.ndarray, scoop: Scoop, kind: str, rehandle: bool = False) -> Action:
        p = self.pose
        pose = p.ws.pose
        motion = None
        if p.bucket is not None:
            view = SoilState(self.site.grid, elevation, self._tv, self._loose)
            motion = approach_motion(view, pose, p.bucket, scoop, self.machine)
        p.loaded = scoop.expected_volume_m3
        p.loaded_rehandle = rehandle
        p.last_scoop = scoop
        # The ground before the dig, to put the soil back exactly if no dump point takes it.
        sw = scoop.sweep
        reach = sw.length + sw.width + 1.0
        rs, cs = SoilState(self.site.grid, elevation, self._tv, self._loose).window(sw.x0 - reach, sw.y0 - reach, sw.x0 + reach, sw.y0 + reach)
        self._undo = (rs, cs, elevation[rs, cs].copy(), dirt_height(elevation[rs, cs], self.site.elevation0[rs, cs]))
        p.cycles += 1
        dur = scoop.duration_s + (motion.duration_s if motion is not None else 0.0)
        return Action(kind, p.ws.index, scoop.zone, scoop=scoop, volume_m3=scoop.expected_volume_m3, motion=motion, duration_s=dur, rehandle=rehandle)

    def _dig(self, elevation: np.ndarray) -> Action | None:
        p, cfg = self.pose, self.config
        if p.zone_i >= len(self.order):
            p.phase = "refine"
            return None
        name = self.order[p.zone_i]
        log = p.zones[name]
        if log.cells == 0 or self.zone_complete(elevation, name):
            if log.ended is None:
                log.ended = "complete" if log.cells else "empty"
            p.zone_i += 1
            p.no_progress = 0
            return None
        from planning.local.mask import zone_centre

        if not self._has_room(elevation, zone_centre(self.machine, name, p.ws.pose)):
            log.ended = "no_dump_zone_with_room"
            p.corner.append("no_dump_zone_with_room")
            p.phase = "done"
            return None
        rs, cs = p.ws.window
        diggable = p.patch0 & self.pending(elevation, (rs, cs))  # per scoop: on the window only
        view = self._view(elevation, diggable)
        scoop = plan_scoop(view, p.ws.pose, name, self.machine, seed=self._seed(p.ws.index, p.cycles))
        if scoop.expected_volume_m3 < cfg.min_scoop_volume:
            p.no_progress += 1
            if p.no_progress >= cfg.no_progress_cycles:
                log.ended = "no_scoop_removes_soil"
                p.corner.append(f"no_scoop_removes_soil:{name}")
                p.zone_i += 1
                p.no_progress = 0
            return None
        p.no_progress = 0
        return self._scoop_action(elevation, scoop, "scoop")

    def _refine(self, elevation: np.ndarray) -> Action | None:
        """Grading sweeps over each dug zone (front zone grown by 10 %), the edge on the target."""
        p, cfg = self.pose, self.config
        dug = [n for n in self.order if p.zones[n].cells > 0]
        if p.refine_pass >= cfg.refinement_passes or not dug:
            p.phase = "rehandle" if cfg.rehandle else "done"
            return None
        rs, cs = p.ws.window
        if not p.sweeps or p.sweep_k >= len(p.sweeps):
            if p.sweeps:  # a zone's pass is over
                p.refine_zone += 1
                p.sweeps, p.sweep_k = [], 0
            if p.refine_zone >= len(dug):
                p.refine_zone = 0
                p.refine_pass += 1
                if p.refine_removed <= 0:  # a pass that removed nothing ends the refinement
                    p.refine_pass = cfg.refinement_passes
                p.refine_removed = 0.0
                return None
            with np.errstate(invalid="ignore"):
                diggable = p.patch0 & (elevation[rs, cs] - self.site.target[rs, cs] > 1e-3)
            view = self._view(elevation, diggable)
            p.sweeps = grading_sweeps(view, p.ws.pose, self.machine, dug[p.refine_zone])
            p.sweep_k = 0
            if not p.sweeps:
                p.sweeps = [None]  # type: ignore[list-item]
                p.sweep_k = 1
                return None
        while p.sweep_k < len(p.sweeps):
            s = p.sweeps[p.sweep_k]
            p.sweep_k += 1
            if s is not None and s.expected_volume_m3 > 1e-4:
                if not self._has_room(elevation, s.end[:2]):
                    p.corner.append("no_dump_zone_with_room")
                    p.phase = "done"
                    return None
                p.refine_removed += s.expected_volume_m3
                return self._scoop_action(elevation, s, "refine")
        return None

    def _rehandle(self, elevation: np.ndarray) -> Action | None:
        """Neutral soil in reach of a dig zone goes on to a permanent dump in reach of a dump zone."""
        p, cfg = self.pose, self.config
        ws = p.ws
        if not cfg.rehandle or not ws.permanent.any():
            p.phase = "done"
            return None
        rs, cs = ws.window
        d = dirt_height(elevation[rs, cs], self.site.elevation0[rs, cs])
        reach = np.zeros_like(ws.neutral)
        for n in self.order:
            reach |= ws.zones[n]
        src = ws.neutral & reach & (d > cfg.rehandle_min_thickness)
        if not src.any() or p.zone_i >= 2 * len(self.order):
            p.phase = "done"
            return None
        zi = p.zone_i % len(self.order) if p.zone_i >= len(self.order) else p.zone_i
        if p.zone_i < len(self.order):  # restart the zone sweep for re-handling
            p.zone_i = len(self.order)
            zi = 0
        name = self.order[zi]
        if not self._has_room(elevation, ws.pose[:2], permanent_only=True):
            p.phase = "done"
            return None
        view = self._view(elevation, src, target=self.site.elevation0[rs, cs])
        scoop = plan_scoop(view, ws.pose, name, self.machine, seed=self._seed(ws.index, p.cycles))
        if scoop.expected_volume_m3 < cfg.min_scoop_volume:
            p.no_progress += 1
            if p.no_progress >= cfg.no_progress_cycles:
                p.zone_i += 1
                p.no_progress = 0
            return None
        p.no_progress = 0
        return self._scoop_action(elevation, scoop, "scoop", rehandle=True)

    def _done(self, elevation: np.ndarray) -> Action:
        p = self.pose
        if p.reason is None:
            corner = [c for c in p.corner if c != "nothing_to_dig"]
            if all(c.startswith("no_scoop_removes_soil") for c in corner) and all(self.zone_complete(elevation, n) for n in self.order):
                corner = []  # the zone's digging stalled, but refinement finished it: the pose is complete
            p.reason = corner[0].split(":")[0] if corner else ("nothing_to_dig" if "nothing_to_dig" in p.corner else "complete")
        return Action("done", p.ws.index, reason=p.reason)

    def dig_state(self, state: SoilState) -> SoilState:
        """``state`` as the last dig sees it: it cuts only the cells the planner let it (offline simulation)."""
        return SoilState(state.grid, state.elevation, self._tv, state.loose)
