"""Soil simulation (paper §III-C, eqs. 4-5) against analytic truth: mass, limits, swept prisms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from planning.soil import SoilConfig, SoilState, Sweep, apply_dump, apply_scoop
from sitemap.errors import SitemapError

X0, Y0 = 2_600_000.0, 1_200_040.0  # LV95-sized coordinates: absolute values stay float64
H0 = 432.0  # ellipsoidal height of the flat ground


def flat(n: int = 400, target: float | None = None) -> SoilState:
    h = np.full((n, n), H0)
    t = None if target is None else np.full((n, n), target)
    return SoilState.from_arrays(h, 0.1, (X0, Y0), target=t)


def center(state: SoilState) -> tuple[float, float]:
    b = state.grid.bounds
    return 0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])


def prism(length: float, width: float, depth: float, tan_pen: float) -> float:
    """Volume of the swept prism: a penetration wedge to ``depth`` then a constant-depth drag."""
    pen = depth / tan_pen
    if length <= pen:
        return width * 0.5 * length * length * tan_pen
    return width * (0.5 * depth * pen + depth * (length - pen))


# -- eq. 5: the dump --------------------------------------------------------------------------


@pytest.mark.parametrize("heading", [0.0, 0.7, 2.4])
@pytest.mark.parametrize("swell", [1.0, 1.25])
def test_gaussian_deposit_integrates_to_its_volume(heading, swell):
    st = flat()
    cx, cy = center(st)
    before = st.elevation.copy()
    res = apply_dump(st, cx + 0.03, cy - 0.07, heading, 0.6, width=1.0, config=SoilConfig(swell_factor=swell, relax=False))
    added = float(np.sum(st.elevation - before) * st.cell_area)
    assert added == pytest.approx(0.6 * swell, rel=1e-9)
    assert res.volume_m3 == pytest.approx(0.6 * swell, rel=1e-9)
    assert res.relaxed_m3 == 0.0


def test_deposit_centred_on_the_dump_point_and_long_along_the_edge():
    # N slices spread along the cutting edge (perpendicular to the heading): the deposit's
    # centroid is the dump point and its long axis is the edge direction.
    st = flat()
    cx, cy = center(st)
    heading = 0.6
    before = st.elevation.copy()
    apply_dump(st, cx, cy, heading, 0.6, width=1.6, config=SoilConfig(relax=False, dump_sigma_along=0.3, dump_sigma_across=0.3))
    d = st.elevation - before
    X, Y = st.centers(slice(0, st.grid.shape[0]), slice(0, st.grid.shape[1]))
    m = d.sum()
    mx, my = (d * X).sum() / m, (d * Y).sum() / m
    assert math.hypot(mx - cx, my - cy) < 1e-6
    cov = np.cov(np.vstack([(X - mx).ravel(), (Y - my).ravel()]), aweights=d.ravel(), bias=True)
    w, v = np.linalg.eigh(cov)
    edge = np.array([-math.sin(heading), math.cos(heading)])
    assert abs(abs(v[:, 1] @ edge) - 1.0) < 1e-6  # largest spread along the edge
    # along the edge: slice spacing (uniform over the width, variance w^2/12 minus the
    # discrete-slice correction) plus the slice Gaussian
    n, width = 5, 1.6
    offs = (np.arange(n) + 0.5) / n * width - width / 2
    assert w[1] == pytest.approx(np.mean(offs**2) + 0.3**2, rel=1e-3)
    assert w[0] == pytest.approx(0.3**2, rel=1e-3)


def test_dump_at_the_map_edge_keeps_its_volume_on_known_cells():
    st = flat(120)
    st.elevation[:, :30] = np.nan
    before = np.nan_to_num(st.elevation.copy())
    b = st.grid.bounds
    apply_dump(st, b[0] + 3.05, 0.5 * (b[1] + b[3]), 0.0, 0.5, config=SoilConfig(relax=False))
    assert np.isnan(st.elevation[:, :30]).all()
    assert float(np.nansum(st.elevation - before) * st.cell_area) == pytest.approx(0.5, rel=1e-9)


def test_relaxation_limits_slopes_to_the_repose_angle_and_conserves_volume():
    st = flat(200)
    cx, cy = center(st)
    v0 = st.volume(H0)
    moved = 0.0
    for _ in range(8):
        moved += apply_dump(st, cx, cy, 0.0, 0.8).relaxed_m3
    assert st.volume(H0) == pytest.approx(8 * 0.8, rel=1e-9)
    assert v0 == 0.0
    assert moved > 0.0
    cfg = SoilConfig()
    lim = 0.1 * math.tan(math.radians(cfg.repose_angle_deg)) + cfg.relax_tolerance + 1e-9
    loose = st.loose > 1e-6
    dx = np.abs(np.diff(st.elevation, axis=1))[loose[:, 1:] | loose[:, :-1]]
    dy = np.abs(np.diff(st.elevation, axis=0))[loose[1:, :] | loose[:-1, :]]
    assert max(dx.max(), dy.max()) <= lim


def test_relaxation_moves_only_loose_soil():
    # A cut wall (in-situ soil) steeper than the repose angle stands.
    st = flat(100)
    st.elevation[:, 50:] -= 1.0
    before = st.elevation.copy()
    apply_dump(st, X0 + 1.0, Y0 - 5.0, 0.0, 0.3)  # far from the wall
    assert np.array_equal(st.elevation[:, 49:51], before[:, 49:51])


# -- eq. 4: the scoop -------------------------------------------------------------------------


@pytest.mark.parametrize("heading", [math.pi, 0.4, -2.0])
@pytest.mark.parametrize("length", [0.4, 1.3, 2.5])
def test_scoop_on_flat_ground_matches_the_swept_prism(heading, length):
    st = flat()
    cx, cy = center(st)
    tan_pen = math.tan(0.5)
    sw = Sweep(cx + 0.013, cy - 0.041, heading, length, 1.0, 0.3, 10.0, tan_pen)
    v0 = st.volume(H0)
    res = apply_scoop(st, sw)
    truth = prism(length, 1.0, 0.3, tan_pen)
    assert res.volume_m3 == pytest.approx(truth, rel=0.02)
    assert v0 - st.volume(H0) == pytest.approx(res.volume_m3, rel=1e-9)


def test_scoop_limited_by_a_shallow_target_matches_its_prism():
    st = flat(target=H0 - 0.12)
    cx, cy = center(st)
    tan_pen = math.tan(0.5)
    res = apply_scoop(st, Sweep(cx, cy, 0.9, 2.0, 1.2, 0.3, 10.0, tan_pen))
    assert res.volume_m3 == pytest.approx(prism(2.0, 1.2, 0.12, tan_pen), rel=0.02)


def test_scoop_stops_when_the_bucket_holds_v_max():
    st = flat()
    cx, cy = center(st)
    tan_pen = math.tan(0.5)
    res = apply_scoop(st, Sweep(cx, cy, math.pi, 4.0, 1.0, 0.3, 0.5, tan_pen))
    assert res.volume_m3 == pytest.approx(0.5, rel=1e-9)
    # the drag length at which the analytic prism holds 0.5 m3
    pen = 0.3 / tan_pen
    l_full = pen + (0.5 - 0.5 * 0.3 * pen) / 0.3
    assert res.drag_length_m == pytest.approx(l_full, rel=0.02)


@pytest.mark.parametrize("slope_deg", [15.0, 30.0])
def test_scoop_on_a_wall_of_known_slope(slope_deg):
    # Ground falls toward the cabin with a known slope down to a flat target at the toe;
    # the edge depth is min(u tan g, h_max, h(u) - target), integrated analytically.
    n = 300
    st = flat(n)
    X, Y = st.centers(slice(0, n), slice(0, n))
    heading = 0.4
    cx, cy = center(st)
    u_cell = (X - cx) * math.cos(heading) + (Y - cy) * math.sin(heading)
    s = math.tan(math.radians(slope_deg))
    toe = 1.6  # along-track distance where the wall meets the target
    st.elevation = H0 + s * (toe - u_cell)
    st.target = np.full((n, n), H0)
    tan_pen = math.tan(0.5)
    length, width, hmax = 2.4, 1.0, 0.3
    res = apply_scoop(st, Sweep(cx, cy, heading, length, width, hmax, 10.0, tan_pen))

    def depth(u):
        return max(0.0, min(u * tan_pen, hmax, s * (toe - u)))

    truth = width * quad(depth, 0.0, length, points=[hmax / tan_pen, toe - hmax / s, toe], limit=200)[0]
    assert res.volume_m3 == pytest.approx(truth, rel=0.05)


def test_scoop_never_cuts_below_target_or_h_max():
    rng = np.random.default_rng(3)
    n = 200
    st = flat(n)
    X, Y = st.centers(slice(0, n), slice(0, n))
    st.elevation = H0 + 0.4 * np.sin(X / 1.7) * np.cos(Y / 2.3) + rng.normal(0, 0.02, (n, n))
    st.target = H0 - 0.2 + 0.3 * np.sin(Y / 3.1)
    b = st.grid.bounds
    for _ in range(40):
        before = st.elevation.copy()
        x = rng.uniform(b[0] + 3, b[2] - 3)
        y = rng.uniform(b[1] + 3, b[3] - 3)
        apply_scoop(st, Sweep(x, y, rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 3.0), 1.0, 0.3, rng.uniform(0.3, 2.0), math.tan(0.5)))
        floor = np.maximum(st.target, before - 0.3)
        assert np.all(st.elevation >= np.minimum(before, floor) - 1e-12)
        assert np.all(st.elevation <= before)


def test_scoop_and_dump_sequence_conserves_volume():
    rng = np.random.default_rng(11)
    st = flat(300, target=H0 - 1.0)
    b = st.grid.bounds
    v0 = st.volume(H0)
    moved = 0.0
    for _ in range(30):
        x = rng.uniform(b[0] + 4, b[2] - 4)
        y = rng.uniform(b[1] + 4, b[3] - 4)
        got = apply_scoop(st, Sweep(x, y, rng.uniform(-math.pi, math.pi), 2.5, 1.0, 0.3, 0.8, math.tan(0.5)))
        moved += got.volume_m3
        apply_dump(st, rng.uniform(b[0] + 4, b[2] - 4), rng.uniform(b[1] + 4, b[3] - 4), rng.uniform(-3, 3), got.volume_m3)
    assert moved > 10.0
    assert abs(st.volume(H0) - v0) <= 1e-6 * moved


def test_scoop_takes_loose_soil_first():
    st = flat(200)
    cx, cy = center(st)
    apply_dump(st, cx - 1.0, cy, 0.0, 0.6, config=SoilConfig(relax=False))
    loose_before = st.loose.sum() * st.cell_area
    got = apply_scoop(st, Sweep(cx, cy, math.pi, 2.0, 1.0, 0.3, 10.0, math.tan(0.5)))
    assert loose_before - st.loose.sum() * st.cell_area <= got.volume_m3 + 1e-12
    assert np.all(st.loose >= 0)


# -- bad input ------------------------------------------------------------------------------


def test_dump_off_the_map_is_a_one_line_error_and_changes_nothing():
    st = flat(50)
    before = st.elevation.copy()
    with pytest.raises(SitemapError) as e:
        apply_dump(st, X0 - 100.0, Y0 + 100.0, 0.0, 0.5)
    assert "\n" not in str(e.value) and "outside the grid" in str(e.value)
    st.elevation[:] = np.nan
    with pytest.raises(SitemapError, match="no elevation"):
        apply_dump(st, X0 + 2.5, Y0 - 2.5, 0.0, 0.5)
    assert np.isnan(st.elevation).all()
    st.elevation = before.copy()
    with pytest.raises(SitemapError, match="volume"):
        apply_dump(st, X0 + 2.5, Y0 - 2.5, 0.0, float("nan"))
    assert np.array_equal(st.elevation, before)


def test_state_roundtrips_through_grid_layers():
    st = flat(40, target=H0 - 0.5)
    g = st.to_grid()
    back = SoilState.from_grid(g)
    assert np.array_equal(back.elevation, st.elevation) and np.array_equal(back.target, st.target)
    assert back.cut_remaining() == pytest.approx(40 * 40 * 0.01 * 0.5, rel=1e-12)
