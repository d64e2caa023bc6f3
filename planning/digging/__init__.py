"""The digging planner (paper §III-F): the best scoop for a zone of a base pose.

``plan_scoop(state, base_pose, zone, machine, seed=0)`` maximises the scooped
volume (eq. 7) over the scoop's start ``(r, theta)`` in the zone's sector by
Bayesian optimisation (20 Cartesian-uniform jittered points + 10 expected-
improvement refinements of a scikit-learn Gaussian process: 30 calls of the
simulated scoop, :mod:`planning.soil`). It returns a :class:`Scoop`: start,
cutting-edge waypoints x/y/z in the site CRS with the bucket attitude and times,
the expected volume and the duration. ``grading_sweeps`` gives the refinement
sweeps, ``dump_motion`` / ``approach_motion`` the in-air Hermite paths. ``method`` picks a baseline instead:
``"grid"`` (30-point polar grid), ``"random"`` (30 uniform samples) or
``"exhaustive"`` (a 75 x 80 polar grid). Example::

    from planning.digging import plan_scoop
    from planning.soil import SoilState, apply_scoop
    from sitemap.machine import MachineProfile

    machine = MachineProfile()
    state = SoilState.from_grid(site_grid)                    # elevation + target_elevation
    scoop = plan_scoop(state, (x, y, yaw), "front", machine, seed=7)
    got = apply_scoop(state, scoop)                           # got.volume_m3 == scoop.expected_volume_m3

Same state, pose, zone and seed give the identical scoop. Errors a user can cause
(zone outside the grid, no elevation in the zone's window, a zone with
``r_in >= r_out``) raise a one-line :class:`sitemap.errors.SitemapError`.
"""

from __future__ import annotations

import numpy as np

from planning.digging.motions import (
    Motion,
    air_motion,
    approach_motion,
    dump_motion,
    grading_sweeps,
)
from planning.digging.objective import ScoopObjective, check_zone, resolve_zone
from planning.digging.optimizer import (
    SearchResult,
    bayesian_search,
    cartesian_sampler,
    grid_search,
    random_search,
)
from planning.digging.scoop import Scoop, build_scoop
from planning.soil import SoilState
from planning.workspace import points_in_zone
from sitemap.errors import SitemapError
from sitemap.machine import MachineProfile, Zone

__all__ = [
    "Motion",
    "Scoop",
    "ScoopObjective",
    "SearchResult",
    "air_motion",
    "approach_motion",
    "bayesian_search",
    "cartesian_sampler",
    "check_zone",
    "dump_motion",
    "grading_sweeps",
    "grid_search",
    "plan_scoop",
    "random_search",
    "resolve_zone",
    "scoop_at",
    "zone_cut_volume",
]

METHODS = ("bo", "grid", "random", "exhaustive")


def plan_scoop(
    state: SoilState,
    base_pose: tuple[float, float, float],
    zone: Zone | str,
    machine: MachineProfile | None = None,
    *,
    seed: int = 0,
    method: str = "bo",
) -> Scoop:
    """The best scoop in ``zone`` of ``base_pose`` (x, y, yaw; site CRS, yaw CCW from +x).

    ``state`` is not changed. ``seed`` drives the sampler and is recorded on the scoop.
    """
    machine = machine or MachineProfile()
    z = resolve_zone(machine, zone)
    obj = ScoopObjective(state, base_pose, z, machine)
    dp = machine.digging
    rng = np.random.default_rng(seed)
    if method == "bo":
        res = bayesian_search(obj, rng, dp.n_init, dp.n_iter, dp.init_noise)
    elif method == "grid":
        res = grid_search(obj, 5, 6)
    elif method == "random":
        res = random_search(obj, dp.n_init + dp.n_iter, rng)
    elif method == "exhaustive":
        res = grid_search(obj, 75, 80, centred=False)
    else:
        raise SitemapError(f"unknown digging method '{method}' (use one of {', '.join(METHODS)})")
    return build_scoop(obj, res.r, res.theta, res.volume_m3, seed=seed, evaluations=res.evaluations, method=method)


def scoop_at(state: SoilState, base_pose: tuple[float, float, float], zone: Zone | str, r: float, theta: float, machine: MachineProfile | None = None) -> Scoop:
    """The scoop started at a given machine-frame ``(r, theta)`` (no search; one call)."""
    machine = machine or MachineProfile()
    obj = ScoopObjective(state, base_pose, resolve_zone(machine, zone), machine)
    return build_scoop(obj, r, theta, obj(r, theta), seed=None, evaluations=1, method="fixed")


def zone_cut_volume(state: SoilState, base_pose: tuple[float, float, float], zone: Zone | str, machine: MachineProfile | None = None) -> float:
    """Soil still above the target (m3) on the cells whose centres lie in ``zone`` of the pose."""
    machine = machine or MachineProfile()
    z = resolve_zone(machine, zone)
    bx, by, yaw = base_pose
    rs, cs = state.window(bx - z.r_max, by - z.r_max, bx + z.r_max, by + z.r_max)
    if rs.stop <= rs.start or cs.stop <= cs.start:
        return 0.0
    px, py = state.centers(rs, cs)
    inside = points_in_zone(z, bx, by, yaw, px, py)
    a = state.available_depth(rs, cs)
    a = np.where(np.isfinite(a), a, 0.0)  # no target: nothing "left to dig" is defined
    return float(a[inside].sum() * state.cell_area)
