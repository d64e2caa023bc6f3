"""rasterize on the simulator's sample site (``sitemap.synth``), two terrain seeds.

The truth is the world's own mesh: ``world.top_height`` and ``world.ground_height``
ray-cast it vertically. The cloud is built like a survey map: the mesh ray-cast
(open3d RaycastingScene) from 2 m high stations along the survey loop and round the
pit, fence and wall, each shooting at targets spread over the site (plus the
buildings outside it and the sky), 1.5 cm Gaussian noise on every coordinate, stray
points in the air and below ground, written in ECEF at 1 mm like map.laz and
cropped to the site with ``--bounds``, as a user grids the site.

Elevation RMSE is over every covered cell, none left out. The truth is the true top
at the cell centre, except at object edges: where the true top jumps by more than
0.2 m within the cell grown by 3 sigma of the horizontal noise (4.5 cm), the survey
cannot say on which side of the cell border a face stands (a face is sampled 10-100x
more densely than the ground beside it and its points scatter ~3 sigma across the
border), and the truth is the true surface within that grown cell: the face, i.e.
any height from its foot to its top (for a rail in the air: the rail's or the
ground's height). A height above the object or below the ground there is an error.
The stricter reading (at edges, the highest true top in the grown cell) is printed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import shapely
from pyproj import CRS, Transformer
from test_raster_site import cells_to_enu, top_surface_error, write_ecef_laz

pytestmark = pytest.mark.slow  # ~20-30 s a seed: world, ray casting, rasterize, truth

SEEDS = (0, 1)
NOISE = 0.015  # m, per coordinate
GROW = 3 * NOISE  # how far the noise carries a point into a neighbouring cell
JUMP = 0.2  # m
RAYS = 2_400_000
# Stations off the loop: round the pit, both sides of the fence and the wall, the corners.
EXTRA_STATIONS = [(-25.0, -6.0), (-25.0, -22.0), (-34.0, -14.0), (-15.0, -14.0), (5.0, -19.0), (5.0, -28.0), (22.0, -16.0),
                  (34.0, -24.0), (-35.0, -27.0), (-32.0, 27.0), (36.0, 27.0), (-20.0, 9.0), (-20.0, 15.0)]  # fmt: skip


def stations(world) -> np.ndarray:
    """Sensor positions (ENU): every 10 m along the survey loop plus EXTRA_STATIONS, 2 m above ground."""
    from sitemap.synth.trajectory import DEFAULT_WAYPOINTS, Loop

    loop = Loop(list(DEFAULT_WAYPOINTS))
    xy = np.vstack([loop.xy(np.arange(0.0, loop.length, 10.0)), np.asarray(EXTRA_STATIONS)])
    return np.column_stack([xy, world.ground_height(xy[:, 0], xy[:, 1]) + 2.0])


def survey_cloud(world, n_rays: int, seed: int, max_range: float = 45.0, with_hits: bool = False):
    """ENU points: per station 80 % of the rays at ground targets spread over the site,
    10 % over the site and 25 m round it, 10 % in random directions up to 45 deg up.
    ``with_hits``: also the noise-free surface hits (the points before noise, no strays)."""
    import open3d as o3d

    rng = np.random.default_rng(seed)
    scene = world.scene()
    x0, y0, x1, y1 = world.features["bounds"]
    st = stations(world)
    per = n_rays // len(st)
    out = []
    for o in st:
        m_in, m_out = int(per * 0.8), int(per * 0.1)
        k = per - m_in - m_out
        tx = np.r_[rng.uniform(x0, x1, m_in), rng.uniform(x0 - 25, x1 + 25, m_out)]
        ty = np.r_[rng.uniform(y0, y1, m_in), rng.uniform(y0 - 25, y1 + 25, m_out)]
        tz = world.ground_height(tx, ty)
        d = np.column_stack([tx, ty, np.where(np.isfinite(tz), tz, o[2] - 2.0)]) - o
        az = rng.uniform(0.0, 2 * np.pi, k)
        el = np.arcsin(rng.uniform(0.0, math.sin(math.radians(45.0)), k))
        d = np.vstack([d / np.linalg.norm(d, axis=1, keepdims=True), np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])])
        rays = np.hstack([np.broadcast_to(o, d.shape), d]).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        hit = np.isfinite(t) & (t > 0.5) & (t < max_range)
        out.append(o + d[hit] * t[hit, None])
    pts = np.vstack(out)
    hits = pts.copy() if with_hits else None
    pts += rng.normal(0.0, NOISE, pts.shape)
    # Strays: dust and birds 1-8 m above the top, multipath 0.5-2 m below the ground.
    sx, sy = rng.uniform(x0, x1, 300), rng.uniform(y0, y1, 300)
    up = np.column_stack([sx, sy, world.top_height(sx, sy) + rng.uniform(1.0, 8.0, 300)])
    bx, by = rng.uniform(x0, x1, 100), rng.uniform(y0, y1, 100)
    down = np.column_stack([bx, by, world.ground_height(bx, by) - rng.uniform(0.5, 2.0, 100)])
    cloud = np.vstack([pts, up, down])
    return (cloud, hits) if with_hits else cloud


def site_bounds_utm(world, crs: CRS) -> tuple[float, float, float, float]:
    """Bounding box, in the grid CRS, of the site's ENU bounds."""
    x0, y0, x1, y1 = world.features["bounds"]
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    e = world.frame.enu_to_ecef(corners)
    X, Y, _ = Transformer.from_crs(CRS.from_epsg(4978), crs.to_3d(), always_xy=True).transform(e[:, 0], e[:, 1], e[:, 2])
    return float(np.min(X)), float(np.min(Y)), float(np.max(X)), float(np.max(Y))


def object_outlines(world, solid_only: bool = False):
    """Outlines of the object footprints (candidates for cells where the top jumps);
    ``solid_only``: only objects that stand on the ground (not the rails)."""
    f = world.features
    fence = f["fence"]
    parts = [f["wall"].footprint] + ([] if solid_only else [fence.line.buffer(0.015)])  # rails are 3 cm square
    parts += [shapely.Point(p).buffer(fence.post_radius) for p in fence.posts]
    parts += [shapely.Point(p).buffer(f["poles"].radius) for p in f["poles"].xy]
    parts += [b.footprint for b in f["blocks"]]
    return shapely.union_all([shapely.boundary(p) for p in parts])


def elevation_errors(world, x, y, est, half: float, grow: float):
    """(error per cell, edge mask, highest true top in the grown cell): see
    test_raster_site.top_surface_error; the lower rail (1.0 m) is a true surface too."""
    pts = shapely.points(x, y)
    reach = (half + grow) * math.sqrt(2) + 0.01
    near = np.isfinite(est) & shapely.dwithin(object_outlines(world), pts, reach)
    solid = near & shapely.dwithin(object_outlines(world, solid_only=True), pts, reach)
    err, edge, hi = top_surface_error(est, x, y, world.top_height, half, grow, near, solid, JUMP)
    rail = edge & ~solid
    if rail.any():
        low_rail = world.ground_height(x[rail], y[rail]) + 1.0
        e = err[rail]
        for z in (low_rail - 0.015, low_rail + 0.015):
            d = est[rail] - z
            e = np.where(np.abs(d) < np.abs(e), d, e)
        err[rail] = e
    return err, edge, hi


@dataclass
class WorldRun:
    seed: int
    world: object
    grid: object
    report: dict
    x: np.ndarray  # ENU cell centres
    y: np.ndarray
    elev_enu: np.ndarray
    ground_enu: np.ndarray
    top_true: np.ndarray
    ground_true: np.ndarray
    elev_err: np.ndarray  # error against the true surface the cell can show (elevation_errors)
    edge: np.ndarray  # object edge within the cell grown by 3 sigma
    top_max: np.ndarray  # highest true top within the grown cell (edges)
    in_site: np.ndarray


@pytest.fixture(scope="module", params=SEEDS, ids=lambda s: f"seed{s}")
def run(request, tmp_path_factory) -> WorldRun:
    from sitemap.raster.rasterize import rasterize
    from sitemap.synth import WorldConfig, build_world

    seed = request.param
    world = build_world(WorldConfig(seed=seed))
    laz = write_ecef_laz(tmp_path_factory.mktemp(f"world{seed}") / "map.laz", survey_cloud(world, RAYS, seed), world.frame)
    bounds = site_bounds_utm(world, CRS.from_epsg(32632))
    result = rasterize(laz, workers=2, bounds=bounds)
    grid = result.grid
    x, y, ze = cells_to_enu(grid, grid["elevation"], world.frame)
    _, _, zg = cells_to_enu(grid, grid["ground"], world.frame)
    x0, y0, x1, y1 = world.features["bounds"]
    err, edge, hi = elevation_errors(world, x, y, ze, grid.resolution / 2, GROW)
    return WorldRun(
        seed, world, grid, result.report, x, y, ze, zg, world.top_height(x, y), world.ground_height(x, y), err, edge, hi,
        (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1),
    )  # fmt: skip


def _rmse(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))


def test_elevation_and_ground_rmse(run):
    g = run.grid
    covered = np.isfinite(g["elevation"]) & run.in_site
    err = run.elev_err
    has_g = np.isfinite(g["ground"]) & run.in_site & np.isfinite(run.ground_true)
    err_g = run.ground_enu - run.ground_true
    rmse_e, rmse_g = _rmse(err[covered]), _rmse(err_g[has_g])
    # The stricter readings, printed for the record (docs/rasterize.md explains them):
    # at edges against the highest true top in the grown cell, and the old exclusion.
    centre = run.elev_enu - run.top_true
    err_top = np.where(run.edge, run.elev_enu - run.top_max, err)
    emax = run.elev_enu + (np.asarray(g["elevation_max"], float) - np.asarray(g["elevation"], float))
    unseen = covered & run.edge & (emax < run.top_max - 0.1)  # no point within 10 cm of the top: the survey never saw it
    print(
        f"seed {run.seed}: covered {covered.sum() / run.in_site.sum():.3f} of the site; elevation RMSE {rmse_e * 100:.2f} cm over all "
        f"{covered.sum()} covered cells ({(covered & run.edge).sum()} within 3 sigma of an edge), {(covered & (np.abs(err) > 0.1)).sum()} off by > 10 cm; "
        f"at edges against the highest true top: {_rmse(err_top[covered]) * 100:.2f} cm ({unseen.sum()} edge cells whose top no point came within 10 cm of); "
        f"centre truth leaving out edge cells {_rmse(centre[covered & ~run.edge]) * 100:.2f} cm; ground RMSE {rmse_g * 100:.2f} cm over {has_g.sum()} cells"
    )
    assert covered.sum() > 0.9 * run.in_site.sum()
    assert rmse_e <= 0.03
    assert (covered & (np.abs(err) > 0.1)).sum() < 1e-3 * covered.sum()
    # the session-1 reading still holds: centre truth, edge cells left out, and few of them
    assert (covered & run.edge).sum() < 0.01 * covered.sum()
    assert _rmse(centre[covered & ~run.edge]) <= 0.03
    assert rmse_g <= 0.05
    # No tail hidden by the mean: 99.9 % of the ground cells within 15 cm.
    assert np.percentile(np.abs(err_g[has_g]), 99.9) < 0.15
    # Heights are ellipsoidal: the site origin is at 540 m.
    lo, hi = run.report["height_range"]["ground"]
    assert 530.0 < lo < hi < 550.0


def _cells_within(run, xy, radius: float) -> np.ndarray:
    return np.hypot(run.x - xy[0], run.y - xy[1]) <= radius


def test_fence_posts_wall_poles_not_traversable(run):
    f, trav = run.world.features, run.grid["traversable"]
    measured = np.isfinite(run.grid["elevation"])
    seen = 0
    for p in f["fence"].posts:
        near = _cells_within(run, p, f["fence"].post_radius + 0.05)  # the cells the post stands in
        assert near.any()
        seen += int(measured[near].any())
        assert trav[near].max() == 0, f"fence post at {p} traversable"
    assert seen >= len(f["fence"].posts) - 1  # the survey sees (nearly) every post
    for p in f["poles"].xy:
        assert trav[_cells_within(run, p, f["poles"].radius + 0.05)].max() == 0, f"pole at {p} traversable"
    wall = shapely.contains_xy(f["wall"].footprint.buffer(0.05), run.x, run.y)
    assert wall.sum() > 200 and measured[wall].mean() > 0.5
    assert trav[wall].max() == 0
    for b in f["blocks"]:  # containers and the parked excavator
        if b.kind != "building":
            inside = shapely.contains_xy(b.footprint, run.x, run.y)
            assert trav[inside].max() == 0, f"{b.kind} traversable"


def test_open_ground_traversable_pit_walls_not(run):
    f, g = run.world.features, run.grid
    trav, slope = g["traversable"], g["slope"]
    pts = shapely.points(run.x, run.y)
    covered = np.isfinite(g["elevation"])
    fence = f["fence"]
    objects = [f["wall"].footprint, fence.line.buffer(fence.post_radius), *[b.footprint for b in f["blocks"]]]
    objects += [shapely.Point(p).buffer(f["poles"].radius) for p in f["poles"].xy]
    x0, y0, x1, y1 = f["bounds"]
    open_ground = covered & (run.x > x0 + 1) & (run.x < x1 - 1) & (run.y > y0 + 1) & (run.y < y1 - 1)
    open_ground &= ~shapely.dwithin(shapely.union_all(objects), pts, 1.5) & ~shapely.dwithin(f["pit"], pts, 1.0)
    for pile, _ in f["piles"]:  # ~30 deg flanks: not open ground
        open_ground &= ~shapely.dwithin(pile, pts, 1.0)
    print(f"seed {run.seed}: open ground traversable {trav[open_ground].mean():.4f} of {open_ground.sum()} cells")
    assert open_ground.sum() > 300_000
    assert trav[open_ground].mean() > 0.995
    # Pit walls (40 deg, steeper than the 20 deg limit): 0.4 m clear of their top and foot.
    run_m = f["pit_depth"] / math.tan(math.radians(40.0))
    d = shapely.distance(f["pit_floor"], pts)
    wall = covered & (d > 0.4) & (d < run_m - 0.4)
    print(f"seed {run.seed}: pit wall slope median {np.nanmedian(slope[wall]):.1f} deg over {wall.sum()} cells")
    assert wall.sum() > 2000
    assert np.nanmedian(slope[wall]) == pytest.approx(40.0, abs=3.0)
    assert trav[wall].max() == 0
    # The pit floor (flat, 2.5 m down) is ground, not an object: traversable where seen.
    floor = covered & shapely.contains_xy(f["pit_floor"].buffer(-0.5), run.x, run.y)
    assert floor.sum() > 300 and trav[floor].mean() > 0.95


def test_stray_points_rejected(run):
    rep = run.report
    assert rep["points"]["strays_rejected"] + rep["coverage"]["lone_cells_dropped"] >= 300
    # Nothing stands above the tallest thing on the site (the 5.2 m stacked containers, 5 m poles).
    top = run.elev_enu[np.isfinite(run.grid["elevation"]) & run.in_site]
    assert top.max() < np.nanmax(run.top_true[run.in_site]) + 0.1
