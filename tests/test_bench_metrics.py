"""Benchmark metrics on hand-made poses with analytically known values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import CRS
from shapely.geometry import box

from planning.bench.datasets import BenchSite
from planning.bench.metrics import MetricsConfig, evaluate, path_length, path_score, workspace_score, workspace_score_digbench
from sitemap.machine import MachineProfile

M = MachineProfile()
CRS32 = CRS.from_epsg(32632)
FINE = MetricsConfig(resolution_m=0.05)


def site(dig, obstacles=None, extent=None) -> BenchSite:
    return BenchSite("t", "foundations", CRS32, dig, obstacles, extent)


def test_scores_follow_eqs_10_and_11():
    assert path_length(np.array([[0, 0], [3, 4], [3, 10]])) == pytest.approx(11.0)
    assert path_score(20.0, 400.0) == pytest.approx(1.0)
    assert workspace_score(4, 100.0, 7.5) == pytest.approx(4 * 0.5 * math.pi * 7.5**2 / 100)
    assert workspace_score_digbench(4, 100.0, 7.5) == pytest.approx(4 * math.pi**2 / 2 * 7.5**2 / 100)
    # The two forms differ by the constant factor pi.
    assert workspace_score_digbench(7, 321.0, 6.0) / workspace_score(7, 321.0, 6.0) == pytest.approx(math.pi)


def test_coverage_of_one_pose_is_a_disc_and_strict_coverage_its_dig_zones():
    dig = box(-50, -50, 50, 50)
    m = evaluate(site(dig), np.array([[0.0, 0.0, 0.3]]), M, FINE)
    assert m.coverage == pytest.approx(math.pi * M.r_max**2 / dig.area, rel=0.01)
    zones = sum((z.angle_max - z.angle_min) / 2 * (z.r_max**2 - z.r_min**2) for z in M.zones if z.dig)
    assert m.coverage_strict == pytest.approx(zones / dig.area, rel=0.01)
    assert m.success and m.n_poses == 1 and m.S_p == 0.0
    assert m.S_w == pytest.approx(0.5 * math.pi * M.r_max**2 / dig.area)


def test_full_coverage_of_a_small_area_and_path_score():
    # A 1.5 m x 3 m pit right in front of two poses 2 m apart: every cell is within R_max and
    # inside the front zone (4.5..7 m ahead, +-0.95 rad) of the first pose.
    dig = box(5.0, -1.5, 6.5, 1.5)
    poses = np.array([[0.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    m = evaluate(site(dig), poses, M, FINE)
    assert m.coverage == 1.0 and m.coverage_strict == 1.0
    assert m.S_p == pytest.approx(2.0 / math.sqrt(dig.area))
    assert m.success


def test_a_pose_on_ground_an_earlier_pose_dug_fails():
    dig = box(-30, -30, 30, 30)
    # Pose 1 stands inside pose 0's front zone (5.75 m ahead of it).
    m = evaluate(site(dig), np.array([[0.0, 0.0, 0.0], [5.75, 0.0, 0.0]]), M)
    assert not m.success and m.n_on_dug == 1 and m.first_on_dug == 1
    # Backing up by the pose spacing along the lane never stands on dug ground.
    lane = np.array([[-2.5 * k, 0.0, 0.0] for k in range(10)])
    assert evaluate(site(dig), lane, M).n_on_dug == 0
    # Ground an earlier pose reaches is not dug yet if a later pose reaches it too: the later one may dig it.
    # (Pose 2 returns to pose 0's stand after pose 1 has left.)
    m = evaluate(site(dig), np.array([[0.0, 0.0, 0.0], [5.75, 0.0, 0.0], [0.0, 0.0, 0.0]]), M)
    assert m.n_on_dug == 0 and m.success
    # Dug ground only counts inside the dig area: outside it the machine may stand anywhere.
    small = box(4.0, -1.0, 8.0, 1.0)
    assert evaluate(site(small), np.array([[0.0, 0.0, 0.0], [5.75, 4.0, 0.0]]), M).n_on_dug == 0


def test_collisions_and_off_map_poses_fail():
    dig = box(0, 0, 20, 20)
    wall = box(-10, -3, -8, 30)
    # Footprint 5 m long, 3 m wide. Facing north 1 m from the wall's face (x = -8) it overlaps
    # the wall by 0.5 m; facing east 2.5 m from it, it just touches (within the tolerance).
    hit = evaluate(site(dig, obstacles=wall), np.array([[-7.0, 5.0, math.pi / 2], [-5.5, 5.0, 0.0]]), M)
    assert hit.n_collisions == 1 and not hit.success
    clear = evaluate(site(dig, obstacles=wall), np.array([[-6.0, 5.0, math.pi / 2]]), M)
    assert clear.n_collisions == 0 and clear.success
    ext = box(-5, -5, 25, 25)
    off = evaluate(site(dig, extent=ext), np.array([[10.0, 10.0, 0.0], [24.0, 10.0, 0.0]]), M)
    assert off.n_off_map == 1 and not off.success and "off the map" in off.reasons[0]


def test_no_poses_is_a_failure():
    m = evaluate(site(box(0, 0, 10, 10)), np.empty((0, 3)), M)
    assert not m.success and m.coverage == 0.0 and m.reasons == ["no base poses"]


def test_coverage_ceiling_is_the_ground_a_free_stand_reaches():
    """A 2 m wide strip running 40 m into a wall, open ground before it: no footprint
    (5.6 m x 3.6 m with the margin) fits in the strip, so only its first R_max - 1.8 m
    (a stand turned across the mouth) is within R_max of a free stand."""
    from planning.bench.metrics import coverage_ceiling

    m = MachineProfile()
    strip = box(0, -1, 40, 1)
    extent = box(-30, -20, 60, 20)
    obstacles = extent.difference(strip.union(box(-30, -20, 0, 20)))
    site = BenchSite("strip", "exterior", CRS.from_epsg(32632), strip, obstacles, extent)
    expected = (m.r_max - 1.8) / 40.0  # stands up to x = -1.8 (half the margin width)
    assert coverage_ceiling(site, m) == pytest.approx(expected, abs=0.02)
    open_site = BenchSite("open", "foundations", CRS.from_epsg(32632), box(0, 0, 30, 20))
    assert coverage_ceiling(open_site, m) == 1.0
