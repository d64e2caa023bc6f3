"""The parametrised scoop (paper §III-F, Table 1) as a trajectory of the cutting edge.

Phases: penetration along the bucket axis (attitude ``gamma_min``) down to
``h_max`` or the target; the radial drag toward the cabin at that depth, attitude
linear from ``gamma_min`` to ``gamma_max`` (``gamma_max_dirt`` in loose soil); the
stop when the bucket holds ``V_max``, at the self-collision radius or where the
drag leaves the dig zone; and the closing, ``h_c`` up (vertical in loose soil,
along ``gamma_max`` otherwise). Times assume the Table 1 bucket speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planning.digging.objective import ScoopObjective
from planning.soil import SoilState, Sweep

LOOSE_THICKNESS = 0.1  # m of dumped soil under the entry point that make it "loose soil"


@dataclass(frozen=True)
class Scoop:
    """One scoop, ready for :func:`planning.soil.apply_scoop` and for the execution stack.

    ``waypoints``: (n, 3) cutting-edge x, y, z in the site CRS (heights as the grid's);
    ``attitude``: (n,) bucket attitude (rad); ``times``: (n,) s from the start.
    ``r, theta``: the start in the machine frame (m; rad from the forward axis, CCW).
    """

    zone: str
    r: float
    theta: float
    start: tuple[float, float, float]
    waypoints: np.ndarray
    attitude: np.ndarray
    times: np.ndarray
    expected_volume_m3: float
    duration_s: float
    sweep: Sweep
    loose_soil: bool
    seed: int | None
    evaluations: int
    method: str

    @property
    def end(self) -> tuple[float, float, float]:
        """Where the closed bucket is (the last waypoint)."""
        return tuple(float(v) for v in self.waypoints[-1])


def _surface(state: SoilState, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    row, col = state.grid.rowcol(x, y)
    rows, cols = state.grid.shape
    ok = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    out = np.full(np.shape(x), np.nan)
    out[ok] = state.elevation[row[ok], col[ok]]
    return out


def build_scoop(obj: ScoopObjective, r: float, theta: float, volume: float, *, seed: int | None, evaluations: int, method: str, step: float = 0.1) -> Scoop:
    """The trajectory of the scoop starting at ``(r, theta)`` on the objective's state."""
    st, dp = obj.state, obj.machine.digging
    sw = obj.sweep(r, theta)
    drag = obj.drag_end(r, theta)
    c, s = math.cos(sw.heading), math.sin(sw.heading)
    u = np.unique(np.append(np.arange(0.0, drag, step), drag))
    x, y = sw.x0 + u * c, sw.y0 + u * s
    h = _surface(st, x, y)
    h0 = float(h[0]) if np.isfinite(h[0]) else float(np.nanmax(st.elevation[obj.rows, obj.cols]))
    h = np.where(np.isfinite(h), h, h0)
    row, col = st.grid.rowcol(np.array([sw.x0]), np.array([sw.y0]))
    rows, cols = st.grid.shape
    inside = 0 <= row[0] < rows and 0 <= col[0] < cols
    loose = bool(inside and st.loose[row[0], col[0]] >= LOOSE_THICKNESS)
    tgt = np.full(u.shape, -np.inf)
    rr, cc = st.grid.rowcol(x, y)
    ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
    tgt[ok] = st.target[rr[ok], cc[ok]]
    tgt = np.where(np.isnan(tgt), h, tgt)  # NaN target: not to be dug
    pen = u * sw.tan_pen if math.isfinite(sw.tan_pen) else np.full(u.shape, sw.h_max)
    depth = np.clip(np.minimum(np.minimum(pen, sw.h_max), h - tgt), 0.0, None)
    z = h - depth
    g_end = dp.gamma_max_dirt if loose else dp.gamma_max
    pen_len = sw.h_max / sw.tan_pen  # 0 for a grading sweep (tan_pen = inf)
    span = max(drag - pen_len, 1e-9)
    att = np.where(u <= pen_len, dp.gamma_min, dp.gamma_min + (g_end - dp.gamma_min) * np.clip((u - pen_len) / span, 0.0, 1.0))
    # Closing: h_c up, vertically in loose soil, else along the final attitude (toward the cabin).
    back = 0.0 if loose else dp.h_closing / math.tan(g_end)
    xc, yc, zc = x[-1] + back * c, y[-1] + back * s, z[-1] + dp.h_closing
    wp = np.column_stack([np.append(x, xc), np.append(y, yc), np.append(z, zc)])
    att = np.append(att, g_end)
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    times = np.concatenate([[0.0], np.cumsum(seg)]) / dp.velocity
    return Scoop(
        zone=obj.zone.name,
        r=float(r),
        theta=float(theta),
        start=(float(sw.x0), float(sw.y0), float(z[0])),
        waypoints=wp,
        attitude=att,
        times=times,
        expected_volume_m3=float(volume),
        duration_s=float(times[-1]),
        sweep=sw,
        loose_soil=loose,
        seed=seed,
        evaluations=int(evaluations),
        method=method,
    )
