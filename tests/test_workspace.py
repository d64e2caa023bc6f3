"""Workspace geometry (paper Fig. 5) and the spacings derived from it (Fig. 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Point
from shapely.ops import unary_union

from planning.workspace import (
    dig_zone_polygon,
    footprint_polygon,
    lane_spacing,
    points_in_dig_zones,
    points_in_zone,
    pose_spacing,
    workspace_polygons,
    zone_polygon,
)
from sitemap.machine import Footprint, MachineProfile, Zone


@pytest.fixture(scope="module")
def machine() -> MachineProfile:
    return MachineProfile()


def test_zone_polygon_is_the_annular_sector(machine):
    front = machine.zone("front")
    poly = zone_polygon(front, 0.0, 0.0, 0.0, resolution=512)
    exact = 0.5 * (front.angle_max - front.angle_min) * (front.r_max**2 - front.r_min**2)
    assert poly.is_valid
    assert poly.area == pytest.approx(exact, rel=1e-4)


def test_zones_follow_the_pose(machine):
    x, y, yaw = 500_000.0, 5_200_000.0, math.radians(30)
    polys = workspace_polygons(machine, x, y, yaw)
    assert set(polys) == {z.name for z in machine.zones}
    r = 0.5 * (machine.zone("front").r_min + machine.zone("front").r_max)
    ahead = Point(x + r * math.cos(yaw), y + r * math.sin(yaw))
    behind = Point(x - r * math.cos(yaw), y - r * math.sin(yaw))
    assert polys["front"].contains(ahead) and not polys["front"].contains(behind)
    left = Point(x + 5.5 * math.cos(yaw + 1.4), y + 5.5 * math.sin(yaw + 1.4))
    assert polys["front_left"].contains(left) and not polys["front_right"].contains(left)
    assert dig_zone_polygon(machine, x, y, yaw).contains(ahead)
    assert not dig_zone_polygon(machine, x, y, yaw).contains(Point(x - 5.5 * math.cos(yaw), y - 5.5 * math.sin(yaw)))


def test_footprint_rectangle_with_margin(machine):
    fp = machine.footprint
    p = footprint_polygon(machine, 10.0, 20.0, math.pi / 2, margin=True)
    assert p.area == pytest.approx((fp.length + 2 * fp.margin) * (fp.width + 2 * fp.margin))
    x0, y0, x1, y1 = p.bounds  # rotated by 90°: length along y
    assert (x1 - x0) == pytest.approx(fp.width + 2 * fp.margin)
    assert (y1 - y0) == pytest.approx(fp.length + 2 * fp.margin)
    assert footprint_polygon(machine, 0, 0, 0, margin=False).area == pytest.approx(fp.length * fp.width)


def test_spacings_come_from_the_profile():
    m = MachineProfile()
    assert pose_spacing(m) == pytest.approx(2.5)  # front zone 4.5-7.0 m
    # Worst case across the lane is the front sides' outer arc: a chord of one pose
    # spacing (2.5 m) at radius 7.5 m sits at sqrt(7.5² − 1.25²) = 7.395 m.
    w = math.sqrt(7.5**2 - 1.25**2)
    assert 2 * w - 0.15 <= lane_spacing(m) <= 2 * w
    # No literals: a smaller machine gets smaller spacings.
    small = MachineProfile(
        zones=[z.model_copy(update={"r_min": z.r_min / 2, "r_max": z.r_max / 2}) for z in m.zones], footprint=Footprint(length=2.5, width=1.5)
    )
    assert pose_spacing(small) == pytest.approx(1.25)
    assert lane_spacing(small) == pytest.approx(lane_spacing(m) / 2, abs=0.1)


@pytest.mark.parametrize("phase", [0.0, 0.37, 0.81, 1.6, 2.49])
def test_lane_spacing_is_covered_for_any_phase(machine, phase):
    """A lane of poses at pose_spacing covers ±lane_spacing/2 whatever the poses' phase (Fig. 8)."""
    s, w = pose_spacing(machine), lane_spacing(machine) / 2
    xs = phase + s * np.arange(-8, 9)
    dug = unary_union([dig_zone_polygon(machine, float(x), 0.0, 0.0, resolution=128) for x in xs])
    gx, gy = np.meshgrid(np.linspace(-5, 5, 41), np.linspace(-w + 0.01, w - 0.01, 61))
    assert shapely.contains_xy(dug.buffer(1e-6), gx, gy).all()
    # ...and it is tight: 0.3 m further out some phase leaves a gap.
    out = w + 0.3
    assert not shapely.contains_xy(dug, np.linspace(-5, 5, 201), np.full(201, out)).all()


def test_points_in_zone_matches_polygons(machine):
    rng = np.random.default_rng(3)
    px, py = rng.uniform(-9, 9, 4000), rng.uniform(-9, 9, 4000)
    x, y, yaw = 1.0, -2.0, 2.5
    for z in machine.zones:
        poly = zone_polygon(z, x, y, yaw, resolution=1024)
        mine = points_in_zone(z, x, y, yaw, px, py)
        ref = shapely.contains_xy(poly, px, py)
        # only points within a hair of the arcs may disagree (polygonised arcs)
        assert (mine != ref).sum() <= 2
    dig = dig_zone_polygon(machine, x, y, yaw, resolution=1024)
    ref = shapely.contains_xy(dig, px, py)
    assert (points_in_dig_zones(machine, x, y, yaw, px, py) != ref).sum() <= 3


def test_zone_across_the_back_wraps_angles():
    z = Zone(name="back", angle_min=math.pi - 0.5, angle_max=math.pi + 0.5, r_min=1.0, r_max=3.0, dump=True)
    assert points_in_zone(z, 0, 0, 0, np.array([-2.0, 2.0]), np.array([0.0, 0.0])).tolist() == [True, False]
    assert zone_polygon(z, 0, 0, 0).contains(Point(-2.0, 0.0))
