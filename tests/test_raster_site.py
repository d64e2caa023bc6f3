"""rasterize on a generated site with known surfaces: accuracy of elevation and
ground against the truth, and traversability of the objects, pit walls and open ground.

The site (ENU metres) is analytic so the truth is exact: undulating sloped terrain,
a pit with 40 deg walls (steeper than the 20 deg limit), a 0.3 m wall, a fence of
posts and rails and two poles. The cloud is what a survey map looks like: dense
top-surface returns, returns on the vertical faces, 1.5 cm noise, stray points in
the air, a few small occlusions (to be filled) and one large one (to stay a gap),
written in ECEF like map.laz.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pyproj import CRS, Transformer

from sitemap.georef import LocalFrame

ORIGIN = (47.408, 8.507, 540.0)  # lat, lon, ellipsoidal h
BOUNDS = (-20.0, -15.0, 20.0, 15.0)  # ENU extent sampled
NOISE = 0.015
PIT_FLOOR = (-14.0, -9.0, -8.0, -4.0)
PIT_DEPTH = 2.0
PIT_SLOPE_DEG = 40.0
WALL = (2.0, 5.85, 10.0, 6.15, 2.0)  # xmin, ymin, xmax, ymax, height above ground
FENCE_Y, FENCE_X, FENCE_H, POST_R, POST_SPACING = -11.0, (-2.0, 13.0), 1.8, 0.05, 2.5
RAIL_Z, RAIL_T = (1.0, 1.77), 0.03
POLES, POLE_R, POLE_H = [(-16.0, 10.0), (15.0, -3.0)], 0.1, 5.0
SMALL_HOLES = [(0.0, 0.0), (5.0, -5.0), (-5.0, 8.0)]  # 0.3 m discs of occlusion (fillable)
SMALL_HOLE_R = 0.15
BIG_HOLE = (14.0, 8.0, 1.5)  # x, y, radius: a 3 m occlusion that must stay a gap


class AnalyticSite:
    """Known surfaces in ENU: ``ground_height`` (bare earth) and ``top_height`` (with objects)."""

    def __init__(self) -> None:
        self.frame = LocalFrame.at(*ORIGIN)
        self.posts = [(x, FENCE_Y) for x in np.arange(FENCE_X[0], FENCE_X[1] + 1e-9, POST_SPACING)]

    def ground_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x, y = np.asarray(x, float), np.asarray(y, float)
        base = 0.02 * x - 0.01 * y + 0.15 * np.sin(x / 6.0) * np.cos(y / 8.0)
        x0, y0, x1, y1 = PIT_FLOOR
        d = np.hypot(np.maximum(np.maximum(x0 - x, x - x1), 0.0), np.maximum(np.maximum(y0 - y, y - y1), 0.0))
        depth = np.maximum(0.0, PIT_DEPTH - d * math.tan(math.radians(PIT_SLOPE_DEG)))
        return base - depth

    def object_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of objects above the ground (0 where there is none)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        h = np.zeros(np.broadcast(x, y).shape)
        wx0, wy0, wx1, wy1, wh = WALL
        h = np.where((x >= wx0) & (x <= wx1) & (y >= wy0) & (y <= wy1), wh, h)
        for px, py in self.posts:
            h = np.where(np.hypot(x - px, y - py) <= POST_R, FENCE_H, h)
        on_rail = (x >= FENCE_X[0]) & (x <= FENCE_X[1]) & (np.abs(y - FENCE_Y) <= RAIL_T / 2)
        h = np.where(on_rail, np.maximum(h, RAIL_Z[1] + RAIL_T / 2), h)
        for px, py in POLES:
            h = np.where(np.hypot(x - px, y - py) <= POLE_R, POLE_H, h)
        return h

    def clearance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Horizontal distance (m) to the nearest object footprint (wall, fence, poles)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        wx0, wy0, wx1, wy1, _ = WALL
        d = np.hypot(np.maximum(np.maximum(wx0 - x, x - wx1), 0.0), np.maximum(np.maximum(wy0 - y, y - wy1), 0.0))
        fx = np.clip(x, FENCE_X[0], FENCE_X[1])
        d = np.minimum(d, np.hypot(x - fx, y - FENCE_Y) - POST_R)
        for px, py in POLES:
            d = np.minimum(d, np.hypot(x - px, y - py) - POLE_R)
        return d

    def top_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.ground_height(x, y) + self.object_height(x, y)


def face_points(site: AnalyticSite, rng: np.random.Generator, density: float) -> np.ndarray:
    """Returns on the vertical faces of the wall, posts and poles (ENU)."""
    out = []
    wx0, wy0, wx1, wy1, wh = WALL
    for (ax, ay), (bx, by) in [((wx0, wy0), (wx1, wy0)), ((wx1, wy0), (wx1, wy1)), ((wx1, wy1), (wx0, wy1)), ((wx0, wy1), (wx0, wy0))]:
        n = int(density * math.hypot(bx - ax, by - ay) * wh)
        u, v = rng.random(n), rng.random(n)
        x, y = ax + u * (bx - ax), ay + u * (by - ay)
        g = site.ground_height(x, y)
        out.append(np.column_stack([x, y, g + v * wh]))
    for (px, py), r, h in [(p, POST_R, FENCE_H) for p in site.posts] + [(p, POLE_R, POLE_H) for p in POLES]:
        n = int(density * 2 * math.pi * r * h)
        a, v = rng.random(n) * 2 * math.pi, rng.random(n)
        x, y = px + r * np.cos(a), py + r * np.sin(a)
        out.append(np.column_stack([x, y, site.ground_height(x, y) + v * h]))
    return np.vstack(out)


def make_cloud(site: AnalyticSite, density: float = 800.0, seed: int = 0, strays: int = 60) -> np.ndarray:
    """ENU points: top-surface returns at ``density`` per m^2, faces, noise, strays, occlusions."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = BOUNDS
    n = int(density * (x1 - x0) * (y1 - y0))
    x, y = rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)
    pts = np.vstack([np.column_stack([x, y, site.top_height(x, y)]), face_points(site, rng, density)])
    pts[:, 2] += rng.normal(0.0, NOISE, len(pts))
    keep = np.ones(len(pts), dtype=bool)
    for hx, hy in SMALL_HOLES:
        keep &= np.hypot(pts[:, 0] - hx, pts[:, 1] - hy) > SMALL_HOLE_R
    bx, by, br = BIG_HOLE
    keep &= np.hypot(pts[:, 0] - bx, pts[:, 1] - by) > br
    pts = pts[keep]
    sx, sy = rng.uniform(x0, x1, strays), rng.uniform(y0, y1, strays)
    stray = np.column_stack([sx, sy, site.top_height(sx, sy) + rng.uniform(1.0, 8.0, strays)])
    return np.vstack([pts, stray])


def write_ecef_laz(path: Path, enu: np.ndarray, frame: LocalFrame) -> Path:
    """A LAZ like map.laz: LAS 1.4, ECEF at 0.001 m, CRS in a WKT VLR."""
    import laspy

    ecef = frame.enu_to_ecef(enu)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.floor(ecef.min(axis=0))
    header.add_crs(CRS.from_epsg(4978))
    las = laspy.LasData(header)
    las.x, las.y, las.z = ecef[:, 0], ecef[:, 1], ecef[:, 2]
    las.write(path)
    return path


def cells_to_enu(grid, z: np.ndarray, frame: LocalFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell centres (grid CRS, ellipsoidal z) -> ENU, through pyproj."""
    X, Y = grid.cell_centers()
    t = Transformer.from_crs(grid.crs.to_3d(), CRS.from_epsg(4978), always_xy=True)
    ex, ey, ez = t.transform(X.ravel(), Y.ravel(), np.nan_to_num(z.ravel().astype(np.float64)))
    enu = frame.ecef_to_enu(np.column_stack([ex, ey, ez]))
    return enu[:, 0].reshape(z.shape), enu[:, 1].reshape(z.shape), enu[:, 2].reshape(z.shape)


def discontinuous(site: AnalyticSite, x: np.ndarray, y: np.ndarray, fn, half: float, jump: float = 0.2) -> np.ndarray:
    """Cells whose true surface jumps by more than ``jump`` inside the cell (edges of objects):
    there no single height is right, so they are left out of the RMSE."""
    offs = np.linspace(-half, half, 11)  # 1 cm apart at 0.1 m: finer than the 3 cm rails
    lo = np.full(np.shape(x), np.inf)
    hi = np.full(np.shape(x), -np.inf)
    for dx in offs:
        for dy in offs:
            v = fn(x + dx, y + dy)
            lo, hi = np.minimum(lo, v), np.maximum(hi, v)
    return (hi - lo) > jump


def top_surface_error(est, x, y, top_fn, half: float, grow: float, near, solid_near, jump: float = 0.2):
    """Error of ``elevation`` per cell against the true surface the cell can show.

    Where the true top is continuous (it varies by at most ``jump`` within the cell
    grown by ``grow``, the survey's horizontal uncertainty): ``est`` minus the true top
    at the cell centre. At an object edge the survey cannot say on which side of the
    cell border a face stands (its points scatter ``grow`` across the border), so the
    true surface within the grown cell is what the cell can show: where a solid
    object's vertical face (standing on the ground: wall, post, pole, container) is
    in it, that surface holds every height from the foot of the face to its top, and
    the error is the distance to that range; elsewhere (rails in the air) the distance
    to the nearest true top found there. The true top is sampled every 1 cm (finer
    than the 3 cm rails) on the candidate cells ``near`` object outlines.

    Returns (error, edge mask, highest true top in the grown cell)."""
    err = est - top_fn(x, y)
    edge = np.zeros(np.shape(x), dtype=bool)
    hi_all = np.full(np.shape(x), np.nan)
    xs, ys, es = x[near], y[near], est[near]
    offs = np.linspace(-(half + grow), half + grow, int(math.ceil(2 * (half + grow) / 0.01 - 1e-9)) + 1)
    lo, hi, nearest = np.full(xs.shape, np.inf), np.full(xs.shape, -np.inf), np.full(xs.shape, np.inf)
    for dx in offs:
        for dy in offs:
            v = top_fn(xs + dx, ys + dy)
            lo, hi = np.minimum(lo, v), np.maximum(hi, v)
            nearest = np.where(np.abs(es - v) < np.abs(nearest), es - v, nearest)
    is_edge = (hi - lo) > jump
    to_range = np.where(es > hi, es - hi, np.where(es < lo, es - lo, 0.0))
    e_near = err[near]
    e_near = np.where(is_edge, np.where(solid_near[near], to_range, nearest), e_near)
    err[near] = e_near
    edge[near] = is_edge
    hi_all[near] = hi
    return err, edge, hi_all


@pytest.fixture(scope="module")
def site() -> AnalyticSite:
    return AnalyticSite()


@pytest.fixture(scope="module")
def site_laz(tmp_path_factory, site) -> Path:
    return write_ecef_laz(tmp_path_factory.mktemp("site") / "map.laz", make_cloud(site), site.frame)


@pytest.fixture(scope="module")
def result(site_laz):
    from sitemap.raster.rasterize import rasterize

    return rasterize(site_laz, workers=2)


def test_grid_is_utm_with_ellipsoidal_heights(result, site):
    grid, rep = result.grid, result.report
    assert grid.crs.to_epsg() == 32632  # UTM 32N holds 8.507 E
    assert rep["crs"]["heights"].startswith("WGS84 ellipsoidal") and grid.tags["vertical_datum"] == "WGS84 ellipsoidal"
    assert grid.resolution == pytest.approx(0.1)
    # Snapped origin: multiples of the resolution.
    assert grid.transform.c / 0.1 == pytest.approx(round(grid.transform.c / 0.1), abs=1e-6)
    # Heights are ellipsoidal: the site origin is at 540 m, terrain within +-3 m of it.
    lo, hi = rep["height_range"]["ground"]
    assert 536.0 < lo < hi < 544.0


def test_elevation_and_ground_accuracy(result, site):
    grid = result.grid
    elev, gnd = grid["elevation"], grid["ground"]
    x, y, ze = cells_to_enu(grid, elev, site.frame)
    _, _, zg = cells_to_enu(grid, gnd, site.frame)
    half = grid.resolution / 2
    covered = np.isfinite(elev)
    # Every covered cell counts. The noise here is vertical only, so the cell is not
    # grown; at an edge the cell may show any height of the faces in it (see
    # top_surface_error), above the top or below the foot is an error.
    near = covered & (site.clearance(x, y) <= half * math.sqrt(2) + 0.01)
    to_post = np.min([np.hypot(x - px, y - py) for px, py in site.posts], axis=0) - POST_R
    solid = near & ~((np.abs(y - FENCE_Y) < 0.2) & (to_post > half * math.sqrt(2)))  # a rail alone is not solid to the ground
    err_all, edge, hi = top_surface_error(ze, x, y, site.top_height, half, 0.0, near, solid)
    rmse_e = float(np.sqrt(np.mean(err_all[covered] ** 2)))
    # Stricter: at edges, against the highest true top within the cell (what a machine meets there).
    err_top = np.where(edge, ze - hi, err_all)
    rmse_top = float(np.sqrt(np.mean(err_top[covered] ** 2)))
    selg = np.isfinite(gnd) & ~discontinuous(site, x, y, site.ground_height, half)
    err_g = zg[selg] - site.ground_height(x[selg], y[selg])
    rmse_g = float(np.sqrt(np.mean(err_g**2)))
    print(
        f"elevation RMSE {rmse_e * 100:.2f} cm over all {covered.sum()} covered cells ({(covered & edge).sum()} at edges); "
        f"against the highest true top at edges {rmse_top * 100:.2f} cm; ground RMSE {rmse_g * 100:.2f} cm over {selg.sum()} cells"
    )
    assert covered.mean() > 0.95
    assert rmse_e <= 0.03
    assert np.mean(np.abs(err_all[covered]) > 0.1) < 1e-3
    assert (covered & edge).sum() < 0.01 * covered.sum()  # the edge rule applies to few cells
    assert rmse_g <= 0.05


def _cells_near(grid, site, pts_enu, radius):
    """Grid cells whose centre lies within ``radius`` (ENU metres) of any of the points."""
    X, Y = grid.cell_centers()
    t = Transformer.from_crs(CRS.from_epsg(4978), grid.crs.to_3d(), always_xy=True)
    out = np.zeros(grid.shape, dtype=bool)
    for px, py in pts_enu:
        e = site.frame.enu_to_ecef(np.array([[px, py, float(site.ground_height(px, py))]]))[0]
        cx, cy, _ = t.transform(*e)
        out |= np.hypot(X - cx, Y - cy) <= radius
        r, c = grid.rowcol(np.array([cx]), np.array([cy]))
        out[r[0], c[0]] = True  # at least the cell holding the point
    return out


def test_objects_not_traversable(result, site):
    grid = result.grid
    trav = grid["traversable"]
    for name, pts in [("fence post", site.posts), ("pole", POLES)]:
        for p in pts:
            near = _cells_near(grid, site, [p], 0.05)
            assert near.any()
            assert trav[near].max() == 0, f"{name} at {p} traversable"
    wx0, wy0, wx1, wy1, _ = WALL
    wall = [(float(x), float(y)) for x in np.arange(wx0 + 0.1, wx1, 0.5) for y in (wy0 + 0.1, 0.5 * (wy0 + wy1), wy1 - 0.1)]
    near = _cells_near(grid, site, wall, 0.05)
    assert trav[near].max() == 0
    rail = [(float(x), FENCE_Y) for x in np.arange(FENCE_X[0], FENCE_X[1], 0.3)]
    assert trav[_cells_near(grid, site, rail, 0.05)].max() == 0


def test_open_ground_traversable_pit_walls_not(result, site):
    grid = result.grid
    trav, slope = grid["traversable"], grid["slope"]
    x, y, _ = cells_to_enu(grid, grid["ground"], site.frame)
    # Open ground: 1 m clear of objects, the pit and occlusions.
    far = site.clearance(x, y) > 1.0
    px0, py0, px1, py1 = PIT_FLOOR
    rim = PIT_DEPTH / math.tan(math.radians(PIT_SLOPE_DEG)) + 1.0
    far &= ~((x > px0 - rim) & (x < px1 + rim) & (y > py0 - rim) & (y < py1 + rim))
    bx, by, br = BIG_HOLE
    far &= np.hypot(x - bx, y - by) > br + 1.0
    far &= (x > BOUNDS[0] + 1) & (x < BOUNDS[2] - 1) & (y > BOUNDS[1] + 1) & (y < BOUNDS[3] - 1)
    print(f"open ground traversable: {trav[far].mean():.4f} of {far.sum()} cells")
    assert trav[far].mean() > 0.995
    # Pit walls (40 deg): cells on the wall at least 0.4 m from its top and bottom edges.
    d = np.hypot(np.maximum(np.maximum(px0 - x, x - px1), 0.0), np.maximum(np.maximum(py0 - y, y - py1), 0.0))
    wall_run = PIT_DEPTH / math.tan(math.radians(PIT_SLOPE_DEG))
    pit_wall = (d > 0.4) & (d < wall_run - 0.4)
    pit_wall &= (x > px0) & (x < px1) | (y > py0) & (y < py1)  # straight parts, not the corners
    assert pit_wall.sum() > 500
    print(f"pit wall slope median {np.nanmedian(slope[pit_wall]):.1f} deg; traversable {trav[pit_wall].mean():.4f}")
    assert np.nanmedian(slope[pit_wall]) == pytest.approx(PIT_SLOPE_DEG, abs=3.0)
    assert trav[pit_wall].max() == 0


def test_holes_filled_small_kept_large(result, site):
    grid, rep = result.grid, result.report
    filled = grid["filled"] > 0
    for hx, hy in SMALL_HOLES:
        near = _cells_near(grid, site, [(hx, hy)], 0.05)
        assert np.isfinite(grid["elevation"][near]).all() and filled[near].all()
    bx, by, br = BIG_HOLE
    inner = _cells_near(grid, site, [(bx, by)], br - 0.3)
    assert np.isnan(grid["elevation"][inner]).all() and not filled[inner].any()
    assert grid["traversable"][inner].max() == 0
    assert rep["unfilled_gaps"]["count"] >= 1
    big = rep["unfilled_gaps"]["largest"][0]["area"]
    assert big == pytest.approx(math.pi * br**2, rel=0.15)
    # The filled cells agree with the truth like measured ones.
    x, y, ze = cells_to_enu(grid, grid["elevation"], site.frame)
    err = ze[filled] - site.top_height(x[filled], y[filled])
    assert np.sqrt(np.mean(err**2)) < 0.03


def test_strays_rejected(result):
    assert result.report["points"]["strays_rejected"] + 0 >= 40
    # No spike: the highest elevation is the poles' top (5 m above ground), nothing above.
    lo, hi = result.report["height_range"]["elevation"]
    assert hi < 540.0 + 1.0 + POLE_H + 0.3


# -- objects wider than the old 8 m window, and low wide ones --------------------------
class BlocksSite:
    """Gently undulating slope with a soil pile (must stay ground) and box objects seen
    from above, as an aerial or mast-mounted survey sees them: a 20 m x 12 m building
    9 m high, a 6 m x 2.4 m container, and a machine's undercarriage 4.2 m x 2.6 m but
    only 1.1 m high (wide and low: the case exponential windows miss)."""

    BOUNDS = (-35.0, -25.0, 35.0, 25.0)
    BLOCKS = [(-22.0, 0.0, 20.0, 12.0, 9.0), (8.0, 14.0, 6.0, 2.4, 2.6), (12.0, -12.0, 4.2, 2.6, 1.1)]  # x, y, length, width, height
    PILE = (14.0, 6.0, 6.0, 2.5)  # x, y, radius, height: cosine bump, flanks up to 33 deg

    def __init__(self) -> None:
        self.frame = LocalFrame.at(*ORIGIN)

    def ground_height(self, x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        px, py, pr, ph = self.PILE
        r = np.hypot(x - px, y - py)
        pile = np.where(r < pr, ph * 0.5 * (1 + np.cos(np.pi * np.minimum(r / pr, 1.0))), 0.0)
        return 0.015 * x - 0.01 * y + 0.2 * np.sin(x / 9.0) * np.cos(y / 11.0) + pile

    def object_height(self, x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        h = np.zeros(np.broadcast(x, y).shape)
        for bx, by, bl, bw, bh in self.BLOCKS:
            h = np.where((np.abs(x - bx) <= bl / 2) & (np.abs(y - by) <= bw / 2), bh, h)
        return h

    def top_height(self, x, y):
        return self.ground_height(x, y) + self.object_height(x, y)

    def cloud(self, density: float = 250.0, seed: int = 5) -> np.ndarray:
        rng = np.random.default_rng(seed)
        x0, y0, x1, y1 = self.BOUNDS
        n = int(density * (x1 - x0) * (y1 - y0))
        x, y = rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)
        pts = np.column_stack([x, y, self.top_height(x, y)])
        walls = []
        for bx, by, bl, bw, bh in self.BLOCKS:  # the faces, sparser than the roofs
            m = int(density * 0.3 * 2 * (bl + bw) * bh)
            s, v = rng.uniform(0, 2 * (bl + bw), m), rng.uniform(0, 1, m)
            wx = np.where(s < bl, bx - bl / 2 + s, np.where(s < bl + bw, bx + bl / 2, np.where(s < 2 * bl + bw, bx + bl / 2 - (s - bl - bw), bx - bl / 2)))
            wy = np.where(
                s < bl, by - bw / 2, np.where(s < bl + bw, by - bw / 2 + (s - bl), np.where(s < 2 * bl + bw, by + bw / 2, by + bw / 2 - (s - 2 * bl - bw)))
            )
            walls.append(np.column_stack([wx, wy, self.ground_height(wx, wy) + v * bh]))
        pts = np.vstack([pts, *walls])
        pts += rng.normal(0.0, NOISE, pts.shape)
        return pts


@pytest.fixture(scope="module")
def blocks_result(tmp_path_factory):
    from sitemap.raster.rasterize import rasterize

    site = BlocksSite()
    laz = write_ecef_laz(tmp_path_factory.mktemp("blocks") / "map.laz", site.cloud(), site.frame)
    return site, rasterize(laz, workers=2)


def test_ground_under_large_and_low_objects(blocks_result):
    site, result = blocks_result
    g = result.grid
    x, y, zg = cells_to_enu(g, g["ground"], site.frame)
    has = np.isfinite(g["ground"])
    err = zg - site.ground_height(x, y)
    on_obj = site.object_height(x, y) > 0
    rmse, rmse_obj = float(np.sqrt(np.mean(err[has] ** 2))), float(np.sqrt(np.mean(err[has & on_obj] ** 2)))
    print(f"ground RMSE {rmse * 100:.2f} cm over {has.sum()} cells, {rmse_obj * 100:.2f} cm under the objects ({(has & on_obj).sum()} cells)")
    assert has.mean() > 0.95
    assert rmse <= 0.05
    assert np.abs(err[has]).max() < 0.3  # no roof left in the ground anywhere
    # Every object, the building and the 1.1 m undercarriage included, stands above the
    # ground and is not traversable (0.2 m in from its edges).
    for bx, by, bl, bw, bh in site.BLOCKS:
        inner = (np.abs(x - bx) <= bl / 2 - 0.2) & (np.abs(y - by) <= bw / 2 - 0.2)
        hag = g["height_above_ground"][inner]
        assert np.nanmedian(hag) == pytest.approx(bh, abs=0.1), (bx, by)
        assert g["traversable"][inner].max() == 0
    # The pile (2.5 m, 33 deg flanks) is terrain: its top stays in the ground.
    px, py, pr, ph = site.PILE
    top = np.hypot(x - px, y - py) < 1.0
    assert np.nanmax(np.abs(err[top & has])) < 0.1
