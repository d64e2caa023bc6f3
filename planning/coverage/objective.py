"""The orientation objective of eq. 3, passed to the θ search as an object.

``J(θ) = c_ax·|θ − φ| + c_p·L_p + c_n·N_w − c_a·A_c``: φ is the area's main axis (the
long side of its minimum rotated rectangle), L_p the path length (lanes, turns
charged at ``turn_cost_m``, transitions), N_w the number of base poses, A_c the
covered area. The corner DP minimises the θ-independent part (its :class:`Weights`);
:meth:`CoverageObjective.terms` adds the axis term and reports every term of a θ
plan. Another objective (a different axis penalty, a soil-aware cost) is another
object with the same two members - the search does not change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

from planning.config import PlannerConfig
from planning.coverage.corner_dp import DPResult, Weights
from planning.workspace import pose_spacing
from sitemap.machine import MachineProfile

__all__ = ["CoverageObjective", "angle_diff", "main_axis", "weights_of"]


def main_axis(poly: Polygon) -> float:
    """φ: direction (rad, in [0, π)) of the long side of the minimum rotated rectangle."""
    rect = poly.minimum_rotated_rectangle
    xy = np.asarray(rect.exterior.coords)
    if len(xy) < 4:
        return 0.0
    e = np.diff(xy[:3], axis=0)
    k = int(np.argmax(np.hypot(e[:, 0], e[:, 1])))
    return float(math.atan2(e[k, 1], e[k, 0]) % math.pi)


def angle_diff(a: float, b: float) -> float:
    """Distance between two undirected axes (rad, in [0, π/2])."""
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


def weights_of(machine: MachineProfile, cfg: PlannerConfig) -> Weights:
    """The corner DP's cost weights (eq. 2-3) for a machine and planner configuration."""
    turn = cfg.turn_cost_m if cfg.turn_cost_m is not None else machine.turn_cost_m
    return Weights(c_p=cfg.c_p, c_n=cfg.c_n, c_a=cfg.c_a, turn_cost_m=turn, step=pose_spacing(machine), detour_factor=cfg.detour_factor, c_s=cfg.c_soil)


@dataclass(frozen=True)
class CoverageObjective:
    """eq. 3 with the configuration's weights: ``c_ax`` (m per rad off the main axis)
    and the corner DP's weights (``c_p``, ``c_n``, ``c_a``, turn cost)."""

    c_ax: float
    weights: Weights

    @classmethod
    def of(cls, machine: MachineProfile, cfg: PlannerConfig) -> CoverageObjective:
        return cls(c_ax=cfg.c_ax, weights=weights_of(machine, cfg))

    def terms(self, theta: float, phi: float, dp: DPResult, area_m2: float) -> dict[str, float]:
        """J and its terms for the DP's solution at orientation ``theta`` of an area with
        main axis ``phi`` (empty if the solution is infeasible)."""
        if not math.isfinite(dp.cost):
            return {}
        w = self.weights
        path = sum(p.path_m for p in dp.patterns) + dp.transitions_m
        turns = sum(p.turns for p in dp.patterns) + dp.transition_turns
        n = sum(p.n_poses for p in dp.patterns)
        cov = sum(p.covered_m2 for p in dp.patterns)
        over = sum(p.overflow_m3 for p in dp.patterns)
        dax = angle_diff(theta, phi)
        J = self.c_ax * dax + w.c_p * (path + turns * w.turn_cost_m) + w.c_n * n - w.c_a * cov + w.c_s * over
        return {
            "J": J,
            "axis_deviation_rad": dax,
            "path_length_m": path,
            "turns": float(turns),
            "n_workspaces": float(n),
            "covered_area_m2": cov,
            "soil_overflow_m3": over,
            "area_m2": area_m2,
        }
