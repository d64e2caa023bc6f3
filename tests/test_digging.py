"""The digging planner (paper §III-F, Table 1, eq. 7) against known optima and analytic volumes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.digging import (
    ScoopObjective,
    approach_motion,
    cartesian_sampler,
    dump_motion,
    grading_sweeps,
    plan_scoop,
    resolve_zone,
    scoop_at,
    zone_cut_volume,
)
from planning.soil import SoilConfig, SoilState, apply_dump, apply_scoop
from sitemap.errors import SitemapError
from sitemap.machine import MachineProfile, Zone

X0, Y0 = 2_600_000.0, 1_200_040.0
H0 = 432.0
POSE = (X0 + 20.0, Y0 - 20.0, 0.35)


@pytest.fixture(scope="module")
def machine() -> MachineProfile:
    return MachineProfile()


def flat(n: int = 400, depth: float = 1.5) -> SoilState:
    return SoilState.from_arrays(np.full((n, n), H0), 0.1, (X0, Y0), target=np.full((n, n), H0 - depth))


def prism(length: float, width: float, depth: float, tan_pen: float) -> float:
    pen = depth / tan_pen
    if length <= pen:
        return width * 0.5 * length * length * tan_pen
    return width * (0.5 * depth * pen + depth * (length - pen))


def test_scoop_on_flat_ground_has_the_prism_volume(machine):
    st = flat()
    dp = machine.digging
    z = machine.zone("front")
    r_stop = max(z.r_min, dp.r_self_collision)
    for r, th in [(5.0, 0.1), (5.6, -0.5), (6.9, 0.8)]:
        s = scoop_at(st, POSE, "front", r, th, machine)
        truth = min(prism(r - r_stop, dp.bucket_width, dp.h_max, math.tan(dp.gamma_min)), dp.v_max)
        assert s.expected_volume_m3 == pytest.approx(truth, rel=0.02)
        # the trajectory: starts on the surface at (r, theta), ends at the stop radius or full
        bx, by, _ = POSE
        assert math.hypot(s.start[0] - bx, s.start[1] - by) == pytest.approx(r, abs=1e-9)
        assert s.start[2] == pytest.approx(H0)
        drag_end = s.waypoints[-2]
        assert math.hypot(drag_end[0] - bx, drag_end[1] - by) >= r_stop - 1e-9
        assert np.all(s.waypoints[:-1, 2] >= H0 - dp.h_max - 1e-9)
        assert s.attitude[0] == dp.gamma_min and s.attitude[-1] == dp.gamma_max
        assert s.waypoints[-1, 2] - s.waypoints[-2, 2] == pytest.approx(dp.h_closing)
        length = np.linalg.norm(np.diff(s.waypoints, axis=0), axis=1).sum()
        assert s.duration_s == pytest.approx(length / dp.velocity)


def test_planned_volume_is_what_the_soil_model_removes(machine):
    st = flat()
    s = plan_scoop(st, POSE, "front", machine, seed=4)
    v0 = st.volume(H0)
    got = apply_scoop(st, s)
    assert got.volume_m3 == pytest.approx(s.expected_volume_m3, rel=1e-9)
    assert v0 - st.volume(H0) == pytest.approx(s.expected_volume_m3, rel=1e-9)


def test_optimiser_finds_a_lone_trench(machine):
    # Only a radial strip one bucket wide at theta* is above the target: the best scoop
    # runs along it, and its volume is that strip's prism (the bucket fits it exactly).
    st = flat(depth=0.0)
    bx, by, yaw = POSE
    X, Y = st.centers(slice(0, st.grid.shape[0]), slice(0, st.grid.shape[1]))
    th_star = 0.42
    e = np.array([math.cos(yaw + th_star), math.sin(yaw + th_star)])
    v = -(X - bx) * e[1] + (Y - by) * e[0]
    a = (X - bx) * e[0] + (Y - by) * e[1]
    strip = (np.abs(v) < 0.5) & (a > 0)
    st.target = np.where(strip, H0 - 0.3, H0)
    dp = machine.digging
    truth = min(prism(7.0 - 4.5, 1.0, 0.3, math.tan(dp.gamma_min)), dp.v_max)
    s = plan_scoop(st, POSE, "front", machine, seed=2)
    assert s.evaluations == dp.n_init + dp.n_iter == 30
    assert abs(s.theta - th_star) < 0.08
    assert s.expected_volume_m3 >= 0.85 * truth


def test_same_seed_same_scoop_and_seed_recorded(machine):
    rng = np.random.default_rng(5)
    st = flat()
    st.elevation += rng.normal(0, 0.1, st.elevation.shape)
    a = plan_scoop(st, POSE, "front_left", machine, seed=9)
    b = plan_scoop(st, POSE, "front_left", machine, seed=9)
    assert a.seed == 9 and (a.r, a.theta) == (b.r, b.theta)
    assert np.array_equal(a.waypoints, b.waypoints) and np.array_equal(a.times, b.times)


def test_sampler_spreads_points_over_the_sector():
    b = np.array([[4.5, 7.0], [-0.95, 0.95]])
    p = cartesian_sampler(b, 20, 0.25, np.random.default_rng(0))
    assert p.shape == (20, 2)
    assert np.all((p[:, 0] >= 4.5) & (p[:, 0] <= 7.0) & (p[:, 1] >= -0.95) & (p[:, 1] <= 0.95))
    xy = np.column_stack([p[:, 0] * np.cos(p[:, 1]), p[:, 0] * np.sin(p[:, 1])])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(20) * 99
    spacing = math.sqrt(0.5 * 1.9 * (7.0**2 - 4.5**2) / 20)
    # a jittered lattice: no two points much closer than the spacing, unlike uniform random
    assert d.min() > 0.25 * spacing
    # and every part of the sector is near a sample
    rr, tt = np.meshgrid(np.linspace(4.6, 6.9, 12), np.linspace(-0.9, 0.9, 12))
    q = np.column_stack([(rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel()])
    assert np.linalg.norm(q[:, None] - xy[None], axis=2).min(axis=1).max() < 1.5 * spacing


def test_loose_soil_scoop_uses_gamma_max_dirt_and_closes_vertically(machine):
    st = flat()
    bx, by, yaw = POSE
    r, th = 6.0, 0.0
    x, y = bx + r * math.cos(yaw + th), by + r * math.sin(yaw + th)
    for _ in range(3):
        apply_dump(st, x, y, yaw, 0.8, config=SoilConfig(relax=False))
    s = scoop_at(st, POSE, "front", r, th, machine)
    assert s.loose_soil
    assert s.attitude[-1] == machine.digging.gamma_max_dirt
    assert s.waypoints[-1, 0] == s.waypoints[-2, 0] and s.waypoints[-1, 1] == s.waypoints[-2, 1]


def test_scoop_never_plans_below_target_or_h_max(machine):
    st = flat()
    X, Y = st.centers(slice(0, 400), slice(0, 400))
    st.elevation = H0 + 0.5 * np.sin(X / 2.0) + 0.3 * np.cos(Y / 1.3)
    st.target = H0 - 0.1 + 0.2 * np.sin(Y / 2.7)
    before = st.elevation.copy()
    for seed in range(3):
        s = plan_scoop(st, POSE, ["front", "front_left", "front_right"][seed], machine, seed=seed)
        apply_scoop(st, s)
    assert np.all(st.elevation >= np.minimum(before, np.maximum(st.target, before - machine.digging.h_max)) - 1e-12)


def test_motions_keep_the_clearance_over_bumpy_ground(machine):
    st = flat()
    X, Y = st.centers(slice(0, 400), slice(0, 400))
    st.elevation = H0 + 0.8 * np.exp(-((X - POSE[0]) ** 2 + (Y - POSE[1] - 5.0) ** 2) / 4.0) + 0.2 * np.sin(X)
    s = plan_scoop(st, POSE, "front", machine, seed=0)
    dp = machine.digging
    dump = dump_motion(st, POSE, s, "back_left", machine)
    assert np.array_equal(dump.waypoints[0], s.waypoints[-1])  # starts at the closed bucket
    for m in (dump, approach_motion(st, POSE, (POSE[0] - 4, POSE[1] + 4, H0 + 2), s, machine)):
        row, col = st.grid.rowcol(m.waypoints[:, 0], m.waypoints[:, 1])
        ground = st.elevation[row, col]
        # after the first point (the bucket may still be in the cut) every point is clear
        assert np.all(m.waypoints[1:, 2] >= ground[1:] + dp.air_clearance - 1e-9)
        assert m.duration_s == pytest.approx(np.linalg.norm(np.diff(m.waypoints, axis=0), axis=1).sum() / dp.air_velocity)
    end = dump_motion(st, POSE, s, "back_left", machine).cylindrical[-1]
    z = machine.zone("back_left")
    assert end[0] == pytest.approx(0.5 * (z.r_min + z.r_max))
    assert end[1] == pytest.approx(0.5 * (z.angle_min + z.angle_max))


def test_grading_sweeps_cover_the_expanded_front_zone(machine):
    st = flat(depth=0.1)
    sweeps = grading_sweeps(st, POSE, machine)
    z = machine.zone("front")
    span = (z.angle_max - z.angle_min) * 1.1
    r_out = z.r_max + 0.05 * (z.r_max - z.r_min)
    assert len(sweeps) == math.ceil(span / (machine.digging.bucket_width / r_out))
    th = np.array([s.theta for s in sweeps])
    assert th.min() < z.angle_min and th.max() > z.angle_max
    assert all(s.r == pytest.approx(r_out) for s in sweeps)
    # edge on the target at once (no wedge): a 0.1 m layer over the whole drag
    r_in = z.r_min - 0.05 * (z.r_max - z.r_min)
    for s in sweeps:
        assert s.expected_volume_m3 == pytest.approx(0.1 * 1.0 * (r_out - max(r_in, machine.digging.r_self_collision)), rel=0.02)


# -- bad input -------------------------------------------------------------------------------


def test_zone_outside_the_grid_is_a_one_line_error(machine):
    st = flat(50)
    with pytest.raises(SitemapError) as e:
        plan_scoop(st, (X0 - 500.0, Y0 + 500.0, 0.0), "front", machine)
    assert "\n" not in str(e.value) and "outside the grid" in str(e.value)


def test_window_without_elevation_is_a_one_line_error(machine):
    st = flat()
    st.elevation[:] = np.nan
    with pytest.raises(SitemapError, match="no data"):
        plan_scoop(st, POSE, "front", machine)


def test_zone_with_r_in_not_below_r_out_is_a_one_line_error(machine, tmp_path):
    bad = tmp_path / "machine.yaml"
    bad.write_text("zones:\n  - {name: front, angle_min: -0.9, angle_max: 0.9, r_min: 7.0, r_max: 4.5, dig: true}\n")
    with pytest.raises(SitemapError) as e:
        MachineProfile.load(bad)
    assert "\n" not in str(e.value) and "machine.yaml" in str(e.value)
    z = Zone.model_construct(name="front", angle_min=-0.9, angle_max=0.9, r_min=7.0, r_max=7.0, dig=True, dump=False)
    with pytest.raises(SitemapError, match="r_in < r_out"):
        plan_scoop(flat(), POSE, z, machine)
    with pytest.raises(SitemapError, match="no zone 'nope'"):
        resolve_zone(machine, "nope")


def test_objective_call_is_cheap_and_counts(machine):
    st = flat()
    obj = ScoopObjective(st, POSE, machine.zone("front"), machine)
    v = obj.many(np.full(5, 6.0), np.linspace(-0.5, 0.5, 5))
    assert obj.evaluations == 5 and np.all(v > 0)


def test_dig_dump_cycle_on_a_site_grid_conserves_volume(machine):
    # The docs example on an in-memory site grid: plan, scoop, swing, dump, repeat.
    from pyproj import CRS

    from sitemap.grid import SiteGrid

    g = SiteGrid.from_bounds(CRS.from_epsg(2056), (X0, Y0 - 40.0, X0 + 40.0, Y0), 0.1)
    g["elevation"] = np.full(g.shape, H0, dtype=np.float32)
    g["target_elevation"] = np.full(g.shape, H0 - 1.0, dtype=np.float32)
    state = SoilState.from_grid(g)
    v0 = state.volume(H0)
    cut0 = zone_cut_volume(state, POSE, "front", machine)
    z = machine.zone("front")
    assert cut0 == pytest.approx(0.5 * (z.angle_max - z.angle_min) * (z.r_max**2 - z.r_min**2) * 1.0, rel=0.01)
    moved = 0.0
    for i in range(4):
        scoop = plan_scoop(state, POSE, "front", machine, seed=i)
        got = apply_scoop(state, scoop)
        swing = dump_motion(state, POSE, scoop, "back_left", machine)
        apply_dump(state, *swing.waypoints[-1, :2], swing.heading, got.volume_m3, machine.digging.bucket_width)
        moved += got.volume_m3
    assert abs(state.volume(H0) - v0) <= 1e-6 * moved
    # part of each bucket comes from beside the zone (the paper counts the next workspace's soil)
    left = zone_cut_volume(state, POSE, "front", machine)
    assert cut0 - moved - 1e-9 <= left < cut0 - 0.5 * moved


def test_nothing_to_dig_gives_a_zero_volume_scoop(machine):
    st = flat(depth=0.0)
    s = plan_scoop(st, POSE, "front", machine, seed=1)
    assert s.expected_volume_m3 == 0.0 and s.evaluations == 30
    assert apply_scoop(st, s).volume_m3 == 0.0


def test_table1_values_come_from_the_machine_profile(tmp_path):
    f = tmp_path / "machine.yaml"
    f.write_text("digging: {h_max: 0.15, bucket_width: 0.8, v_max: 5.0}\n")
    m = MachineProfile.load(f)
    assert m.digging.h_max == 0.15 and m.digging.gamma_min == 0.5  # the rest keeps Table 1
    st = flat()
    s = scoop_at(st, POSE, "front", 7.0, 0.0, m)
    assert s.expected_volume_m3 == pytest.approx(prism(2.5, 0.8, 0.15, math.tan(0.5)), rel=0.02)
    assert np.all(s.waypoints[:-1, 2] >= H0 - 0.15 - 1e-9)


def test_ring_at_the_zone_outer_arc_is_dug_full_depth(machine):
    # Only a 0.4 m ring inside the front zone's outer arc is to dig (0.3 m = h_max deep). A
    # scoop entering on the arc would reach it with the penetration wedge only (at most
    # 0.4^2/2 * tan(gamma_min) = 0.044 m3 a metre of edge); entering a penetration length
    # beyond the arc, the edge is h_max deep across the ring: its prism, 1.0 x 0.4 x 0.3 m.
    st = flat(depth=0.0)
    bx, by, yaw = POSE
    X, Y = st.centers(slice(0, st.grid.shape[0]), slice(0, st.grid.shape[1]))
    r = np.hypot(X - bx, Y - by)
    z = machine.zone("front")
    ring = (r > z.r_max - 0.4) & (r <= z.r_max)
    st.target = np.where(ring, H0 - 0.3, H0)
    s = plan_scoop(st, POSE, "front", machine, seed=3)
    assert math.hypot(s.start[0] - bx, s.start[1] - by) > z.r_max
    assert s.expected_volume_m3 == pytest.approx(1.0 * 0.4 * 0.3, rel=0.1)
