"""The chassis footprint at a pose: one point test and one polygon construction.

A footprint is the rectangle of ``half_length`` (along the heading) by ``half_width``
centred on the pose. Which half extents a caller uses says what it tests: with the
safety margin (collisions), without it (the ground a stand stands on), shrunk by a
tolerance (touching dug ground at the edge is fine) or grown by a pad (keeping clear
of it). :meth:`FootprintBox.of` derives them from the machine profile.

Every "which of these points lie under the stand" test of the planner, the dig-order
checks and the benchmark validator is :meth:`FootprintBox.contains` (or the
module-level :func:`points_in_box` for raw half extents), so all of them agree on
the same rectangle to the last bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from sitemap.machine import MachineProfile

__all__ = ["FootprintBox", "box_polygons", "points_in_box"]


def points_in_box(x: float, y: float, yaw: float, px: np.ndarray, py: np.ndarray, half_length: float, half_width: float) -> np.ndarray:
    """Which points ``(px, py)`` lie in the rectangle of the given half extents centred
    on the pose ``(x, y, yaw)`` (closed: points on the edge are inside)."""
    dx, dy = px - x, py - y
    u = dx * math.cos(yaw) + dy * math.sin(yaw)
    v = -dx * math.sin(yaw) + dy * math.cos(yaw)
    return (np.abs(u) <= half_length) & (np.abs(v) <= half_width)


def box_polygons(poses: np.ndarray, half_length: float, half_width: float) -> np.ndarray:
    """Rectangles (shapely polygons, vectorised) of the half extents at each pose (N × 3)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    hl, hw = half_length, half_width
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw], [hl, hw]])
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x = poses[:, None, 0] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    y = poses[:, None, 1] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    return shapely.polygons(np.stack([x, y], axis=-1))


@dataclass(frozen=True)
class FootprintBox:
    """Half extents of a footprint rectangle (m): along the heading, across it."""

    half_length: float
    half_width: float

    @classmethod
    def of(cls, machine: MachineProfile, margin: bool = False, grow: float = 0.0, floor: float | None = None) -> FootprintBox:
        """The machine's chassis rectangle, with the safety margin on every side if
        ``margin``, grown by ``grow`` (shrunk if negative); ``floor``: the least half
        extent kept when shrinking (None: no floor)."""
        fp = machine.footprint
        m = fp.margin if margin else 0.0
        hl, hw = fp.length / 2 + m, fp.width / 2 + m
        if grow:
            hl, hw = hl + grow, hw + grow
        if floor is not None:
            hl, hw = max(hl, floor), max(hw, floor)
        return cls(hl, hw)

    @property
    def half_diagonal(self) -> float:
        return math.hypot(self.half_length, self.half_width)

    def contains(self, x: float, y: float, yaw: float, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Which points lie under the footprint of the pose (closed rectangle)."""
        return points_in_box(x, y, yaw, px, py, self.half_length, self.half_width)

    def polygons(self, poses: np.ndarray) -> np.ndarray:
        """The footprints of the poses (N × 3) as shapely polygons."""
        return box_polygons(poses, self.half_length, self.half_width)
