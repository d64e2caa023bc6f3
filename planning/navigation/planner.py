"""One leg between two base poses: OMPL's RRT* over Reeds–Shepp curves with the cost of eq. 9.

Known traps of OMPL's Python bindings, and what this module does about them:

* a Python ``stateCost`` on ``StateCostIntegralObjective`` is never called, so the
  objective subclasses ``OptimizationObjective`` and implements both ``stateCost``
  and ``motionCost``;
* RRT* does not stop on its first exact solution, so each trial runs under a
  termination condition counting iterations: a cap, and cost convergence once an
  exact solution exists (a CPU-time cap is only a safety net, recorded when it fires);
* OMPL's RNG: :func:`seed_ompl` puts OMPL's seed generator back to the seed before
  every leg, so a leg's path depends on the seed and the leg alone, not on which legs
  a process planned before it (the benchmark's workers share sites out at random).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planning.navigation.check import resample
from planning.navigation.config import NavigationConfig
from planning.navigation.footprint import FootprintChecker
from planning.navigation.occupancy import NavigationMap
from planning.navigation.rrtstar import rrtstar_trial
from planning.workspace import footprint_half_extents
from sitemap.machine import MachineProfile

_SEED: int | None = None
DIRECT_BLOCKED = "the direct Reeds–Shepp curve is blocked"
REASONS = {"blocked": "footprint on an obstacle or no-drive ground", "dug": "footprint on dug ground", "off_map": "footprint off the map"}


def seed_ompl(seed: int) -> int:
    """Restart OMPL's random numbers from the process's seed; the seed in effect.

    OMPL seeds every RNG it creates (planners, samplers) from one seed generator.
    ``RNG.setSeed`` fixes that generator's first seed once per process and, on later
    calls, restarts the generator from it (logging an error this hides): called
    before every leg, the leg's planners draw the same numbers whatever ran before.
    The first seed stays: later calls with another seed return the first."""
    global _SEED
    from ompl import util as ou

    if _SEED is None:
        ou.setLogLevel(ou.LOG_ERROR)
        _SEED = int(seed)
        ou.RNG.setSeed(_SEED)
        return _SEED
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(_SEED)
    ou.setLogLevel(level)
    return _SEED


@dataclass
class LegResult:
    """A planned leg. ``states``: (N, 3) x, y, yaw at ≤ ``interpolation_m``; ``reverse`` per state."""

    solved: bool
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    reverse: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    length_m: float | None = None
    cost: float | None = None
    time_s: float = 0.0  # wall clock
    cpu_s: float | None = None  # CPU time of the planning thread (the machine may be shared: wall time is not the cost)
    trials: int = 0
    reason: str | None = None
    method: str | None = None  # "direct" (the Reeds–Shepp curve), "rrtstar" or "rrtconnect" (the fallback)
    reeds_shepp_m: float | None = None  # obstacle-free lower bound on the length
    iterations: int = 0  # RRT* iterations over all trials
    time_capped: int = 0  # trials stopped by the wall-clock safety cap (their result depends on the load)

    def as_dict(self) -> dict[str, Any]:
        return {
            "solved": bool(self.solved),
            "states": [{"x_m": float(s[0]), "y_m": float(s[1]), "yaw_rad": float(s[2]), "reverse": bool(r)} for s, r in zip(self.states, self.reverse)],
            "length_m": None if self.length_m is None else float(self.length_m),
            "cost": None if self.cost is None else float(self.cost),
            "time_s": float(self.time_s),
            "cpu_s": None if self.cpu_s is None else float(self.cpu_s),
            "trials": int(self.trials),
            "reason": self.reason,
            "method": self.method,
            "reeds_shepp_m": None if self.reeds_shepp_m is None else float(self.reeds_shepp_m),
            "iterations": int(self.iterations),
            "time_capped": int(self.time_capped),
        }


class _Eq9:
    """The state term of eq. 9: β_n·mean over footprint cells of exp(−γ_n·sdf_dug)."""

    def __init__(self, nav: NavigationMap, machine: MachineProfile, cfg: NavigationConfig) -> None:
        hl, hw = footprint_half_extents(machine, margin=False)
        nu = max(2, int(math.ceil(2 * hl / cfg.cost_sample_m)))
        nv = max(2, int(math.ceil(2 * hw / cfg.cost_sample_m)))
        u = (np.arange(nu) + 0.5) / nu * 2 * hl - hl  # cell centres of the footprint
        v = (np.arange(nv) + 0.5) / nv * 2 * hw - hw
        uu, vv = np.meshgrid(u, v)
        self.u, self.v = uu.ravel(), vv.ravel()
        sdf = nav.sdf_dug()
        self.active = bool(np.isfinite(sdf).any()) and cfg.beta_n > 0
        self.field = cfg.beta_n * np.exp(-cfg.gamma_n * np.minimum(sdf, 50.0)) if self.active else None
        t = nav.transform
        self.x0, self.y1, self.res = float(t.c), float(t.f), float(t.a)
        self.rows, self.cols = nav.shape
        self.cache: dict[tuple[float, float, float], float] = {}

    def __call__(self, x: float, y: float, yaw: float) -> float:
        if not self.active:
            return 0.0
        key = (x, y, yaw)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        c, s = math.cos(yaw), math.sin(yaw)
        px = x + c * self.u - s * self.v
        py = y + s * self.u + c * self.v
        col = np.clip(((px - self.x0) / self.res).astype(np.int64), 0, self.cols - 1)
        row = np.clip(((self.y1 - py) / self.res).astype(np.int64), 0, self.rows - 1)
        val = float(self.field[row, col].mean())
        if len(self.cache) < 200_000:
            self.cache[key] = val
        return val


def _xyyaw(s) -> tuple[float, float, float]:
    return s.getX(), s.getY(), s.getYaw()


class _Setup:
    """OMPL objects of one leg (state space, validity, objective), built once for all trials."""

    def __init__(self, nav: NavigationMap, machine: MachineProfile, cfg: NavigationConfig, start, goal, margin: float | None = None) -> None:
        from ompl import base as ob

        self.cfg = cfg
        self.rho = float(cfg.turning_radius_m or machine.turning_radius_m)
        self.space = ob.ReedsSheppStateSpace(self.rho)
        bx0, by0, bx1, by1 = nav.bounds
        m = cfg.region_margin_m if margin is None else margin
        lo_x, hi_x = max(min(start[0], goal[0]) - m, bx0), min(max(start[0], goal[0]) + m, bx1)
        lo_y, hi_y = max(min(start[1], goal[1]) - m, by0), min(max(start[1], goal[1]) + m, by1)
        b = ob.RealVectorBounds(2)
        b.setLow(0, lo_x)
        b.setHigh(0, max(hi_x, lo_x + 1e-6))
        b.setLow(1, lo_y)
        b.setHigh(1, max(hi_y, lo_y + 1e-6))
        self.space.setBounds(b)
        self.si = ob.SpaceInformation(self.space)
        self.check = FootprintChecker(nav, footprint_half_extents(machine, margin=True), footprint_half_extents(machine, margin=False))
        check = self.check
        self.si.setStateValidityChecker(lambda s: check(s.getX(), s.getY(), s.getYaw()) is None)
        self.si.setStateValidityCheckingResolution(cfg.check_step_m / self.space.getMaximumExtent())
        self.si.setup()
        self.state_cost = _Eq9(nav, machine, cfg)
        self.start = self._state(*start)
        self.goal = self._state(*goal)

    def _state(self, x: float, y: float, yaw: float):
        s = self.space.allocState()
        s.setX(float(x))
        s.setY(float(y))
        # OMPL's bounds hold yaw in [-π, π]: π plus a rounding error is out of them, and
        # RRT-Connect then waits for a goal inside them (planning.navigation.connect).
        s.setYaw(float(math.remainder(yaw, 2 * math.pi)))
        return s

    def motion_cost(self, a: tuple[float, float, float], b: tuple[float, float, float], d: float) -> float:
        return self.cfg.alpha_n * d + 0.5 * d * (self.state_cost(*a) + self.state_cost(*b))

    def objective(self):
        from ompl import base as ob

        setup = self

        class Eq9Objective(ob.OptimizationObjective):
            def stateCost(self, s):  # noqa: N802 - OMPL's name
                return ob.Cost(setup.state_cost(*_xyyaw(s)))

            def motionCost(self, s1, s2):  # noqa: N802 - OMPL's name
                return ob.Cost(setup.motion_cost(_xyyaw(s1), _xyyaw(s2), setup.si.distance(s1, s2)))

        return Eq9Objective(self.si)

    def interpolate(self, waypoints: list, step: float, sub: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """States every ≤ ``step / sub`` m along the Reeds–Shepp curves between waypoints,
        and the indices of those every ≤ ``step`` m (each waypoint among them)."""
        out = [_xyyaw(waypoints[0])]
        keep = [0]
        tmp = self.space.allocState()
        for s1, s2 in zip(waypoints[:-1], waypoints[1:]):
            d = self.space.distance(s1, s2)
            n = max(1, int(math.ceil(d / step - 1e-9))) * sub
            for k in range(1, n + 1):
                self.space.interpolate(s1, s2, k / n, tmp)
                out.append(_xyyaw(tmp))
                if k % sub == 0:
                    keep.append(len(out) - 1)
        return np.array(out, dtype=np.float64), np.array(keep, dtype=np.int64)

    def first_invalid(self, states: np.ndarray) -> str | None:
        for x, y, yaw in states:
            why = self.check(x, y, yaw)
            if why is not None:
                return why
        return None

    def path_cost(self, states: np.ndarray) -> tuple[float, float]:
        """(length, eq. 9 cost) of a densely interpolated path (straight chords between states)."""
        seg = np.hypot(np.diff(states[:, 0]), np.diff(states[:, 1]))
        cost = sum(self.motion_cost(tuple(a), tuple(b), float(d)) for a, b, d in zip(states[:-1], states[1:], seg))
        return float(seg.sum()), float(cost)


def _reverse_flags(states: np.ndarray) -> np.ndarray:
    """Whether the machine drives backward out of each state (the last takes its predecessor's)."""
    if len(states) < 2:
        return np.zeros(len(states), dtype=bool)
    d = np.diff(states[:, :2], axis=0)
    mid = states[:-1, 2] + 0.5 * np.angle(np.exp(1j * (states[1:, 2] - states[:-1, 2])))
    rev = d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid) < 0
    return np.append(rev, rev[-1])


def leg_bounds(start, goal, machine: MachineProfile, cfg: NavigationConfig, margin: float | None = None) -> tuple[float, float, float, float]:
    """The region a leg is planned in: the poses' bounding box grown by ``margin``
    (default ``region_margin_m``) plus the footprint's reach (so a state on the region's
    edge is still checked whole)."""
    hl, hw = footprint_half_extents(machine, margin=True)
    m = (cfg.region_margin_m if margin is None else margin) + math.hypot(hl, hw) + 1.0
    return (min(start[0], goal[0]) - m, min(start[1], goal[1]) - m, max(start[0], goal[0]) + m, max(start[1], goal[1]) + m)


def leg_map(nav: NavigationMap, start, goal, machine: MachineProfile, cfg: NavigationConfig, margin: float | None = None) -> NavigationMap:
    return nav.crop(leg_bounds(start, goal, machine, cfg, margin))


def _finish(res: LegResult, setup: _Setup, waypoints: list, method: str, trials: int, cfg: NavigationConfig) -> bool:
    """Densify ``waypoints``, re-check them, and fill ``res`` if the path is valid."""
    dense, keep = setup.interpolate(waypoints, cfg.interpolation_m, max(1, math.ceil(cfg.interpolation_m / cfg.recheck_step_m - 1e-9)))
    if setup.first_invalid(dense) is not None:
        return False
    states = dense[keep]
    # The output states joined by chords (how a follower or the re-check reads them)
    # depart from the arcs by millimetres: a path grazing a wall is checked that way too.
    if setup.first_invalid(resample(states, cfg.recheck_step_m)) is not None:
        return False
    res.states, res.reverse = states, _reverse_flags(dense)[keep]
    res.length_m = float(sum(setup.space.distance(a, b) for a, b in zip(waypoints[:-1], waypoints[1:])))
    res.cost = setup.path_cost(res.states)[1]  # at ≤ interpolation_m: the trapezoid rule is plenty
    res.solved, res.method, res.trials, res.reason = True, method, trials, None
    return True


def _trial_margin(cfg: NavigationConfig, trial: int) -> float:
    """The region margin of RRT* trial ``trial`` (1-based): the schedule, capped by ``region_margin_m``."""
    return min(cfg.region_margins_m[min(trial, len(cfg.region_margins_m)) - 1] if cfg.region_margins_m else cfg.region_margin_m, cfg.region_margin_m)


def plan_leg(
    nav: NavigationMap,
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    machine: MachineProfile | None = None,
    cfg: NavigationConfig | None = None,
    rrt: bool = True,
) -> LegResult:
    """Plan a drivable path from ``start`` to ``goal`` (x, y, yaw in the map's CRS, metres and radians).

    Never raises for an infeasible leg: ``solved`` is False and ``reason`` says why
    (start or goal invalid and on which layer, or no path within the trials).
    ``rrt=False`` tries the direct Reeds–Shepp curve only.
    """
    machine = machine or MachineProfile()
    cfg = cfg or NavigationConfig()
    seed_ompl(cfg.seed)  # per leg: the leg's random numbers do not depend on the legs before it
    t0, c0 = time.perf_counter(), time.thread_time()
    setup = _Setup(leg_map(nav, start, goal, machine, cfg, cfg.direct_margin_m), machine, cfg, start, goal, cfg.direct_margin_m)
    rs = float(setup.space.distance(setup.start, setup.goal))
    res = LegResult(solved=False, reeds_shepp_m=rs)
    for label, s in (("start", start), ("goal", goal)):
        why = setup.check(*s)
        if why is not None:
            res.reason = f"{label} pose invalid: {REASONS[why]}"
            res.time_s, res.cpu_s = time.perf_counter() - t0, time.thread_time() - c0
            return res

    if cfg.direct_first and setup.si.checkMotion(setup.start, setup.goal) and _finish(res, setup, [setup.start, setup.goal], "direct", 0, cfg):
        res.time_s, res.cpu_s = time.perf_counter() - t0, time.thread_time() - c0
        return res

    if not rrt:
        res.reason = DIRECT_BLOCKED
        res.time_s, res.cpu_s = time.perf_counter() - t0, time.thread_time() - c0
        return res
    last = "no path found within the iteration and time budget"
    setups: dict[float, _Setup] = {}
    for trial in range(1, cfg.trials + 1):
        margin = _trial_margin(cfg, trial)
        if margin not in setups:
            setups[margin] = _Setup(leg_map(nav, start, goal, machine, cfg, margin), machine, cfg, start, goal, margin)
        setup = setups[margin]
        run = rrtstar_trial(setup, cfg)
        res.iterations += run.iterations
        res.time_capped += run.time_capped
        if run.waypoints is None:
            last = f"no path found in {trial} trial(s) of at most {cfg.max_iterations} iterations"
            if res.time_capped:
                last += f" ({res.time_capped} stopped by the {cfg.time_budget_s:g} s cap)"
            continue
        if _finish(res, setup, run.waypoints, "rrtstar", trial, cfg):
            break
        last = "every path found grazed an obstacle between its checked states"
    else:
        if not _connect(res, setups[_trial_margin(cfg, cfg.trials)], cfg):
            if cfg.connect_trials:
                last += f", nor in {cfg.connect_trials} RRT-Connect trial(s) of {cfg.connect_checks} checks"
            res.reason = last + _flush_note(nav, start, goal, machine)
    res.time_s, res.cpu_s = time.perf_counter() - t0, time.thread_time() - c0
    return res


def _connect(res: LegResult, setup: _Setup, cfg: NavigationConfig) -> bool:
    """The RRT-Connect fallback (planning.navigation.connect) on the widest region; fills ``res`` if solved."""
    from planning.navigation.connect import connect_trial

    for k in range(1, cfg.connect_trials + 1):
        run = connect_trial(setup, cfg)
        res.time_capped += run.time_capped
        if run.waypoints is not None and _finish(res, setup, run.waypoints, "rrtconnect", cfg.trials + k, cfg):
            return True
    return False


FLUSH_M = 0.01  # a stand closer than this to what it may not overlap is "flush" against it


def _flush_note(nav: NavigationMap, start, goal, machine: MachineProfile) -> str:
    """Why an unsolved leg may have no path: a stand flush against an obstacle or the map's
    edge. A car leaves (or reaches) a stand whose side lies along a wall only by driving
    straight along it: on any arc a rear corner swings over the wall line."""
    hl, hw = footprint_half_extents(machine, margin=True)
    hl0, hw0 = footprint_half_extents(machine, margin=False)
    grown = FootprintChecker(nav, (hl + FLUSH_M, hw + FLUSH_M), (hl0 + FLUSH_M, hw0 + FLUSH_M))
    flush = [label for label, s in (("start", start), ("goal", goal)) if grown(*s) is not None]
    if not flush:
        return ""
    return f" ({' and '.join(flush)} stand{'s' if len(flush) > 1 else ''} flush against an obstacle, dug ground or the map's edge)"
