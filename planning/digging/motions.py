"""Refinement sweeps and in-air motions (paper §III-F-2, §III-F-3).

In-air paths are cubic Hermite splines in cylindrical coordinates around the cabin
pivot: ``r(s)`` and ``theta(s)`` with zero end velocities, and ``z(s)`` a monotone
piecewise-cubic Hermite (PCHIP) spline through knots set at the highest ground near
each stretch plus the clearance. A monotone piece stays between its two knots and
both knots clear the ground of the stretch, so the whole path does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

from planning.digging.objective import ScoopObjective, resolve_zone
from planning.digging.scoop import Scoop, build_scoop
from planning.soil import SoilState
from sitemap.machine import MachineProfile, Zone

N_KNOTS = 8  # stretches of the z spline
N_SAMPLES = 64  # path samples (ground checks, waypoints)


@dataclass(frozen=True)
class Motion:
    """An in-air bucket path: ``waypoints`` (n, 3) x, y, z in the site CRS, ``times`` (n,) s,
    ``cylindrical`` (n, 3) r, theta (machine frame), z; ``heading``: the bucket's heading at
    the end (radially outward, rad CCW from +x) for :func:`planning.soil.apply_dump`."""

    waypoints: np.ndarray
    times: np.ndarray
    cylindrical: np.ndarray
    duration_s: float
    heading: float
    min_clearance_m: float


def _wrap(a: float) -> float:
    return math.pi - (math.pi - a) % (2 * math.pi)


def _ground_max(state: SoilState, x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
    """Highest known ground within ``radius`` of each point (NaN where none is known).

    The box of each point is :meth:`SoilState.window`'s; all boxes are gathered at once
    (one padded index block, cells beyond a box's own extent masked), not one window each.
    """
    rows, cols = state.grid.shape
    r0, c0 = state.grid.rowcol(x - radius, y + radius)
    r1, c1 = state.grid.rowcol(x + radius, y - radius)
    r0, r1 = np.clip(r0, 0, rows), np.clip(r1 + 1, 0, rows)
    c0, c1 = np.clip(c0, 0, cols), np.clip(c1 + 1, 0, cols)
    nr, nc = max(int(np.max(r1 - r0, initial=0)), 1), max(int(np.max(c1 - c0, initial=0)), 1)
    rr = r0[:, None, None] + np.arange(nr)[None, :, None]
    cc = c0[:, None, None] + np.arange(nc)[None, None, :]
    inside = (rr < r1[:, None, None]) & (cc < c1[:, None, None])
    h = state.elevation[np.minimum(rr, rows - 1), np.minimum(cc, cols - 1)]
    h = np.where(inside & np.isfinite(h), h, -np.inf).reshape(len(x), -1).max(axis=1)
    return np.where(np.isfinite(h), h, np.nan)


def air_motion(
    state: SoilState,
    pose: tuple[float, float, float],
    start: tuple[float, float, float],
    end_xy: tuple[float, float],
    machine: MachineProfile,
    end_z: float | None = None,
) -> Motion:
    """Bucket path from ``start`` (x, y, z) to above ``end_xy``, keeping the clearance.

    The path first lifts vertically if ``start`` is below the clearance; it ends at
    ``end_z`` or the clearance above the ground at ``end_xy``.
    """
    dp = machine.digging
    bx, by, yaw = pose
    r0, r1 = math.hypot(start[0] - bx, start[1] - by), math.hypot(end_xy[0] - bx, end_xy[1] - by)
    # Machine-frame angles in (-pi, pi]: the swing never passes behind the cabin (theta = pi),
    # over the chassis and the machine's back zones' outer edge.
    t0 = _wrap(math.atan2(start[1] - by, start[0] - bx) - yaw)
    t1 = _wrap(math.atan2(end_xy[1] - by, end_xy[0] - bx) - yaw)
    rh = CubicHermiteSpline([0.0, 1.0], [r0, r1], [0.0, 0.0])
    th = CubicHermiteSpline([0.0, 1.0], [t0, t1], [0.0, 0.0])
    s = np.linspace(0.0, 1.0, N_SAMPLES)
    r, t = rh(s), th(s)
    x, y = bx + r * np.cos(t + yaw), by + r * np.sin(t + yaw)
    g = _ground_max(state, x, y, 0.5 * dp.bucket_width)
    g = np.where(np.isfinite(g), g, np.nanmax(g) if np.isfinite(g).any() else start[2])
    need = g + dp.air_clearance
    ks = np.linspace(0.0, 1.0, N_KNOTS + 1)
    stretch = np.minimum(np.searchsorted(ks, s, side="right") - 1, N_KNOTS - 1)
    need_k = np.array([need[stretch == k].max() if np.any(stretch == k) else -np.inf for k in range(N_KNOTS)])
    zk = np.empty(N_KNOTS + 1)
    zk[0] = max(start[2], need_k[0])
    zk[-1] = max(end_z if end_z is not None else -np.inf, need_k[-1])
    zk[1:-1] = np.maximum(need_k[:-1], need_k[1:])
    z = PchipInterpolator(ks, zk)(s)
    cyl = np.column_stack([r, t, z])
    wp = np.column_stack([x, y, z])
    if start[2] < zk[0] - 1e-9:  # vertical lift out of the cut first
        wp = np.vstack([[start[0], start[1], start[2]], wp])
        cyl = np.vstack([[r0, t0, start[2]], cyl])
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    times = np.concatenate([[0.0], np.cumsum(seg)]) / dp.air_velocity
    clear = float(np.min(z - g))
    return Motion(wp, times, cyl, float(times[-1]), float(t1 + yaw), clear)


def dump_motion(
    state: SoilState,
    pose: tuple[float, float, float],
    scoop: Scoop,
    dump_zone: Zone | str,
    machine: MachineProfile,
    r: float | None = None,
    theta: float | None = None,
) -> Motion:
    """From the closed bucket at the scoop's end to the dump point (default: the dump zone's
    centre, or machine-frame ``(r, theta)``), the clearance above its ground."""

    z = resolve_zone(machine, dump_zone)
    r = 0.5 * (z.r_min + z.r_max) if r is None else r
    theta = 0.5 * (z.angle_min + z.angle_max) if theta is None else theta
    bx, by, yaw = pose
    end = (bx + r * math.cos(yaw + theta), by + r * math.sin(yaw + theta))
    return air_motion(state, pose, scoop.end, end, machine)


def approach_motion(
    state: SoilState,
    pose: tuple[float, float, float],
    start: tuple[float, float, float],
    scoop: Scoop,
    machine: MachineProfile,
) -> Motion:
    """From ``start`` (e.g. the last dump point) to the clearance above the scoop's entry point."""
    return air_motion(state, pose, start, scoop.start[:2], machine)


def grading_sweeps(state: SoilState, pose: tuple[float, float, float], machine: MachineProfile, zone: Zone | str = "front") -> list[Scoop]:
    """Refinement sweeps over ``zone`` grown by ``grading_expansion`` (radially and in angle):
    each radially inward with the edge on the target (at most ``h_max`` deep), the cabin
    rotated by one bucket width between them. Each is evaluated on ``state`` as it is."""

    base = resolve_zone(machine, zone)
    dp = machine.digging
    e = 0.5 * dp.grading_expansion
    dr, da = base.r_max - base.r_min, base.angle_max - base.angle_min
    grown = Zone(
        name=f"{base.name}_grading",
        angle_min=base.angle_min - e * da,
        angle_max=base.angle_max + e * da,
        r_min=max(base.r_min - e * dr, 0.0),
        r_max=base.r_max + e * dr,
        dig=True,
    )
    obj = ScoopObjective(state, pose, grown, machine)
    obj.r_stop = max(grown.r_min, dp.r_self_collision)
    obj.tan_pen = math.inf  # the edge starts on the target: no penetration wedge
    step = dp.bucket_width / grown.r_max
    n = max(1, math.ceil((grown.angle_max - grown.angle_min) / step))
    thetas = grown.angle_min + (np.arange(n) + 0.5) * (grown.angle_max - grown.angle_min) / n
    return [build_scoop(obj, grown.r_max, float(t), obj(grown.r_max, float(t)), seed=None, evaluations=1, method="grading") for t in thetas]
