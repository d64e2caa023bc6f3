"""planning.geometry: the one footprint rectangle and the dig-zone sectors, against shapely."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import box

from planning.geometry.footprint import FootprintBox
from planning.geometry.zones import in_zones, place_ring, sector_mask, sector_ring
from sitemap.machine import MachineProfile

M = MachineProfile()
RNG = np.random.default_rng(20261221)  # seed recorded: the sample points


def _rect(x, y, yaw, hl, hw):
    """The rectangle built independently: shapely's box, rotated and moved."""
    return affinity.translate(affinity.rotate(box(-hl, -hw, hl, hw), yaw, origin=(0, 0), use_radians=True), x, y)


@pytest.mark.parametrize("margin,grow", [(False, 0.0), (True, 0.0), (False, -0.1), (False, 0.1)])
def test_footprint_point_test_and_polygons_are_the_rectangle(margin, grow):
    box_ = FootprintBox.of(M, margin=margin, grow=grow)
    m = M.footprint.margin if margin else 0.0
    assert box_.half_length == pytest.approx(M.footprint.length / 2 + m + grow)
    assert box_.half_width == pytest.approx(M.footprint.width / 2 + m + grow)
    poses = np.column_stack([RNG.uniform(-50, 50, 6), RNG.uniform(-50, 50, 6), RNG.uniform(-math.pi, math.pi, 6)])
    polys = box_.polygons(poses)
    for (x, y, yaw), poly in zip(poses, polys):
        truth = _rect(x, y, yaw, box_.half_length, box_.half_width)
        assert poly.symmetric_difference(truth).area < 1e-9
        px, py = x + RNG.uniform(-5, 5, 2000), y + RNG.uniform(-5, 5, 2000)
        pts = shapely.points(px, py)
        clear = shapely.distance(truth.boundary, pts) > 1e-6
        got = box_.contains(x, y, yaw, px, py)
        assert np.array_equal(got[clear], shapely.contains(truth, pts)[clear])


def test_footprint_floor_keeps_a_least_half_extent():
    b = FootprintBox.of(M, grow=-10.0, floor=1e-3)
    assert b.half_length == b.half_width == 1e-3


def test_sector_rings_bracket_the_polar_test():
    zones = [z for z in M.zones if z.dig]
    pose = np.array([[3.0, -2.0, 0.7]])
    outer = [place_ring(sector_ring(z, 360, True, 1e-6), pose)[0] for z in zones]
    inner = [place_ring(sector_ring(z, 360, False, 1e-6), pose)[0] for z in zones]
    px, py = 3.0 + RNG.uniform(-9, 9, 20000), -2.0 + RNG.uniform(-9, 9, 20000)
    dx, dy = px - 3.0, py + 2.0
    r, a = np.hypot(dx, dy), np.arctan2(dy, dx) - 0.7
    exact = in_zones(zones, r, a)
    assert shapely.contains_xy(shapely.union_all(outer), px, py)[exact].all()  # the outer polygons hold every point in
    assert not shapely.contains_xy(shapely.union_all(inner), px, py)[~exact].any()  # the inner ones none outside
    # Grown by d, the polar test holds every point within d of a sector.
    grown = in_zones(zones, r, a, grow=0.3)
    near = shapely.distance(shapely.union_all(inner), shapely.points(px, py)) < 0.3 - 1e-3
    assert grown[near].all()


def test_sector_mask_wraps_bearings():
    z = M.zones[0]  # the front zone, centred on the heading
    r = np.full(3, 0.5 * (z.r_min + z.r_max))
    a = np.array([0.0, 2 * math.pi, -2 * math.pi])
    assert sector_mask(z, r, a).all()
    assert not sector_mask(z, r, a + math.pi).any()
