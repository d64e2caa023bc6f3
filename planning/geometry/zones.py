"""The dig zones' reach: annular sectors around the cabin pivot (paper Fig. 5).

Two forms of one sector (:class:`sitemap.machine.Zone`, angles from the heading):

* the polar point test :func:`sector_mask` on ranges and bearings, optionally
  ``grow``-n so it holds every point within that distance of the sector (its range
  and bearing limits widened; a slight superset at the corners) - the grid
  dig-order check and the workspace membership tests use it;
* polygon rings :func:`sector_ring` that contain (``outer``) or are contained in
  the exact sector, by ``eps`` - the exact dig-order evaluation in the plane uses
  them, so a verdict there holds on every sampling of the ground.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely

from sitemap.machine import Zone

__all__ = ["in_zones", "place_ring", "sector_mask", "sector_ring"]


def sector_mask(zone: Zone, r: np.ndarray, a: np.ndarray, grow: float = 0.0) -> np.ndarray:
    """Points at range ``r`` and bearing ``a`` (rad from the heading, any wrap) in the
    sector, to 1e-9; ``grow``: the sector widened to every point within that distance."""
    da = np.arcsin(np.minimum(1.0, grow / np.maximum(r, grow))) if grow > 0 else 0.0
    lo = zone.angle_min - da
    aa = (a - lo) % (2 * math.pi) + lo
    return (r >= zone.r_min - grow - 1e-9) & (r <= zone.r_max + grow + 1e-9) & (aa <= zone.angle_max + da + 1e-9)


def in_zones(zones: Sequence[Zone], r: np.ndarray, a: np.ndarray, grow: float = 0.0) -> np.ndarray:
    """Points (range ``r``, bearing ``a``) in any of ``zones`` (:func:`sector_mask`)."""
    out = np.zeros(len(r), dtype=bool)
    for z in zones:
        out |= sector_mask(z, r, a, grow)
    return out


def sector_ring(zone: Zone, segments: int, outer: bool, eps: float) -> np.ndarray:
    """Ring (K × 2, machine frame) of a polygon containing (``outer``) or contained in
    the zone's annular sector, with ``eps`` of slack either way; ``segments``: vertices
    per full circle of an arc."""
    span = zone.angle_max - zone.angle_min
    n = max(2, int(math.ceil(segments * span / (2 * math.pi))))
    sec = 1.0 / math.cos(span / (2 * n))  # a chord of the circle lies this factor inside its vertices
    if outer:
        r_out, r_in = (zone.r_max + eps) * sec, max(zone.r_min - eps, 0.0)
        da = eps / max(zone.r_min, 1e-3) if zone.r_min > 0 else 0.0
    else:
        r_out, r_in = zone.r_max - eps, (zone.r_min + eps) * sec if zone.r_min > 0 else 0.0
        da = -eps / max(zone.r_min, 1e-3) if zone.r_min > 0 else 0.0
    a = np.linspace(zone.angle_min - da, zone.angle_max + da, n + 1)
    ring = [np.column_stack([r_out * np.cos(a), r_out * np.sin(a)])]
    # The outer polygon's inner chords cut inside r_min (it grows); the inner one's
    # vertices sit outside r_min by the secant factor so its chords stay outside.
    ring.append(np.column_stack([r_in * np.cos(a[::-1]), r_in * np.sin(a[::-1])]) if r_in > 0 else np.zeros((1, 2)))
    return np.vstack(ring)


def place_ring(ring: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Polygons of ``ring`` (machine frame) at each pose (N × 3), vectorised."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, None, 0] + c * ring[None, :, 0] - s * ring[None, :, 1]
    y = poses[:, None, 1] + s * ring[None, :, 0] + c * ring[None, :, 1]
    xy = np.stack([x, y], axis=-1)
    return shapely.polygons(np.concatenate([xy, xy[:, :1]], axis=1))
