"""The known 3-D construction site the simulator surveys (ground truth for every test).

A site of about 80 m x 60 m in a local ENU frame: smooth uneven terrain with a gentle
slope, an already dug pit (flat floor, walls steeper than 20 deg), soil piles, a thin
site fence (posts + rails), a wall, a few poles, site containers and a parked
excavator, buildings round the site, and a flat open area where the
sample design puts the new dig area (the paper's 15.6 m x 11.5 m pit) with a dump
area beside it.

Everything is a deterministic function of :class:`WorldConfig` (the seed drives only
the terrain noise), so the truth is regenerated from ``world.json`` and no mesh files
are committed. The bare-earth surface is a triangulated height grid; the truth
queries ray-cast the very mesh the LiDAR sees, so truth and measurement agree by
construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
from pydantic import BaseModel
from shapely.affinity import rotate, translate
from shapely.geometry import LineString, Polygon, box

from sitemap.georef import LocalFrame


class Rect(BaseModel):
    """An axis-aligned rectangle in ENU metres."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    def polygon(self) -> Polygon:
        return box(self.xmin, self.ymin, self.xmax, self.ymax)


class PileConfig(BaseModel):
    """A soil pile: an elliptic cosine bump (slopes ~30 deg, near the angle of repose)."""

    x: float
    y: float
    a: float  # semi-axis along the rotated x (m)
    b: float  # semi-axis along the rotated y (m)
    height: float
    yaw_deg: float = 0.0


class BlockConfig(BaseModel):
    """A box-shaped structure standing on the ground: a building, a site container, a machine part."""

    kind: Literal["building", "container", "machine"]
    x: float
    y: float
    length: float  # along the yaw direction (m)
    width: float
    height: float  # above the lowest ground under it (m)
    yaw_deg: float = 0.0
    z_base: float = 0.0  # bottom above the ground (stacked containers, a machine's cab)


# The neighbourhood and the site equipment: buildings round the site (it is in a town),
# office containers, a parked excavator. Besides realism they give LiDAR odometry the
# vertical structure a bare field lacks.
DEFAULT_BLOCKS: tuple[BlockConfig, ...] = (
    BlockConfig(kind="building", x=-16.0, y=41.0, length=30.0, width=12.0, height=15.0),
    BlockConfig(kind="building", x=22.0, y=39.0, length=26.0, width=10.0, height=12.0, yaw_deg=4.0),
    BlockConfig(kind="building", x=-50.0, y=-2.0, length=42.0, width=10.0, height=9.0, yaw_deg=90.0),
    BlockConfig(kind="building", x=53.0, y=-4.0, length=34.0, width=12.0, height=18.0, yaw_deg=88.0),
    BlockConfig(kind="building", x=-20.0, y=-43.0, length=30.0, width=10.0, height=10.0, yaw_deg=-3.0),
    BlockConfig(kind="building", x=24.0, y=-44.0, length=24.0, width=12.0, height=21.0),
    BlockConfig(kind="container", x=14.0, y=5.0, length=6.06, width=2.44, height=2.6),
    BlockConfig(kind="container", x=21.0, y=5.0, length=6.06, width=2.44, height=2.6),
    BlockConfig(kind="container", x=21.0, y=5.0, length=6.06, width=2.44, height=2.6, z_base=2.6),
    BlockConfig(kind="machine", x=-9.0, y=9.5, length=4.2, width=2.6, height=1.1, yaw_deg=20.0),
    BlockConfig(kind="machine", x=-9.2, y=9.4, length=2.8, width=2.4, height=2.0, yaw_deg=20.0, z_base=1.1),
)


class WorldConfig(BaseModel):
    """The site layout. Defaults are the shipped sample site."""

    seed: int = 0
    # Origin of the ENU frame: a site in Zurich-Oerlikon, ellipsoidal height.
    origin_lat: float = 47.408
    origin_lon: float = 8.507
    origin_h: float = 540.0
    bounds: tuple[float, float, float, float] = (-40.0, -30.0, 40.0, 30.0)
    # Terrain mesh: fine grid inside the bounds, coarse apron outside so far beams land.
    resolution_m: float = 0.2
    apron_m: float = 40.0
    apron_resolution_m: float = 1.0
    slope: tuple[float, float] = (0.012, -0.006)  # dz/dx, dz/dy: gentle drainage slope
    noise_amplitude_m: float = 0.25  # RMS of the smooth terrain undulation
    noise_wavelength_m: tuple[float, float] = (18.0, 60.0)
    roughness_m: float = 0.02  # RMS of short-wavelength bumps (3-6 m)
    noise_modes: int = 24
    # Flat open area (noise faded out) holding the design dig and dump areas.
    flat_area: Rect = Rect(xmin=-6.0, ymin=-26.0, xmax=31.0, ymax=-6.0)
    flat_blend_m: float = 6.0
    # Already dug pit: floor rectangle, depth below the rim and wall slope.
    pit_floor: Rect = Rect(xmin=-28.5, ymin=-17.0, xmax=-21.5, ymax=-11.0)
    pit_depth: float = 2.5
    pit_slope_deg: float = 40.0
    piles: list[PileConfig] = [
        PileConfig(x=22.0, y=14.0, a=6.0, b=4.5, height=2.5, yaw_deg=15.0),
        PileConfig(x=6.0, y=15.0, a=5.0, b=3.5, height=2.0, yaw_deg=-30.0),
        PileConfig(x=-6.0, y=16.0, a=3.0, b=3.0, height=1.5),
    ]
    # Site fence south of the dig area: posts every post_spacing_m plus two thin rails.
    fence: tuple[tuple[float, float], tuple[float, float]] = ((-4.0, -24.0), (16.0, -24.0))
    fence_height: float = 1.8
    fence_post_spacing_m: float = 2.5
    fence_post_radius: float = 0.05
    fence_rail_size: float = 0.03
    fence_rail_heights: tuple[float, ...] = (1.0, 1.77)
    # Wall between the two legs of the survey loop.
    wall_center: tuple[float, float] = (-20.0, 12.0)
    wall_length: float = 10.0
    wall_thickness: float = 0.3
    wall_height: float = 2.5
    wall_yaw_deg: float = 0.0
    poles: list[tuple[float, float]] = [(-36.0, 26.0), (36.0, -27.0), (0.0, 27.0), (-12.0, -2.0)]
    pole_radius: float = 0.1
    pole_height: float = 5.0
    blocks: list[BlockConfig] = list(DEFAULT_BLOCKS)
    # Design areas (the sample design.kml): dig 15.6 x 11.5 m (the paper's pit), dump beside it.
    design_dig: Rect = Rect(xmin=-2.0, ymin=-21.5, xmax=13.6, ymax=-10.0)
    design_dig_depth: float = 1.0
    design_dump: Rect = Rect(xmin=17.0, ymin=-21.5, xmax=27.0, ymax=-10.0)
    design_neutral: Rect = Rect(xmin=-13.0, ymin=-22.0, xmax=-6.5, ymax=-13.0)
    design_nogo_margin_m: float = 1.0  # no-go = existing pit rim + margin
    survey_mark: tuple[float, float] = (-8.0, -6.0)


class FenceInfo(NamedTuple):
    line: LineString
    height: float
    posts: list[tuple[float, float]]
    post_radius: float


class WallInfo(NamedTuple):
    footprint: Polygon
    height: float


class BlockInfo(NamedTuple):
    footprint: Polygon
    height: float  # top above the lowest ground under the footprint
    kind: str


class PolesInfo(NamedTuple):
    xy: list[tuple[float, float]]
    radius: float
    height: float


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _rect_distance(x: np.ndarray, y: np.ndarray, r: Rect) -> np.ndarray:
    """Euclidean distance from points to an axis-aligned rectangle (0 inside)."""
    dx = np.maximum(np.maximum(r.xmin - x, x - r.xmax), 0.0)
    dy = np.maximum(np.maximum(r.ymin - y, y - r.ymax), 0.0)
    return np.hypot(dx, dy)


class _Terrain:
    """The analytic bare-earth height z(x, y) the terrain mesh samples."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0x7E44]))
        lo, hi = cfg.noise_wavelength_m
        n = cfg.noise_modes
        wl = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        ang = rng.uniform(0, 2 * np.pi, n)
        self.k = np.column_stack([np.cos(ang), np.sin(ang)]) * (2 * np.pi / wl)[:, None]
        self.phase = rng.uniform(0, 2 * np.pi, n)
        amp = wl / wl.sum()  # longer waves carry more height, like natural terrain
        self.amp = amp * cfg.noise_amplitude_m * math.sqrt(2.0) / math.sqrt(np.sum(amp**2))
        nr = 12
        wlr = rng.uniform(3.0, 6.0, nr)
        angr = rng.uniform(0, 2 * np.pi, nr)
        self.kr = np.column_stack([np.cos(angr), np.sin(angr)]) * (2 * np.pi / wlr)[:, None]
        self.phr = rng.uniform(0, 2 * np.pi, nr)
        self.ampr = np.full(nr, cfg.roughness_m * math.sqrt(2.0 / nr))
        cx = 0.5 * (cfg.pit_floor.xmin + cfg.pit_floor.xmax)
        cy = 0.5 * (cfg.pit_floor.ymin + cfg.pit_floor.ymax)
        self.pit_floor_z = float(self.base(np.array([cx]), np.array([cy]))[0]) - cfg.pit_depth

    def _modes(self, x: np.ndarray, y: np.ndarray, k: np.ndarray, ph: np.ndarray, amp: np.ndarray) -> np.ndarray:
        arg = x[..., None] * k[:, 0] + y[..., None] * k[:, 1] + ph
        return np.cos(arg) @ amp

    def base(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Undisturbed terrain: slope + undulation, faded out over the flat area and the pit."""
        c = self.cfg
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        d = np.minimum(_rect_distance(x, y, c.flat_area), _rect_distance(x, y, self._pit_zone()))
        w = _smoothstep(d / c.flat_blend_m)
        noise = self._modes(x, y, self.k, self.phase, self.amp) + self._modes(x, y, self.kr, self.phr, self.ampr)
        return c.slope[0] * x + c.slope[1] * y + w * noise

    def _pit_zone(self) -> Rect:
        m = self.cfg.pit_depth / math.tan(math.radians(self.cfg.pit_slope_deg)) + 1.0
        f = self.cfg.pit_floor
        return Rect(xmin=f.xmin - m, ymin=f.ymin - m, xmax=f.xmax + m, ymax=f.ymax + m)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bare earth: base terrain, the pit cut into it, the soil piles on top."""
        c = self.cfg
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = self.base(x, y)
        cut = self.pit_floor_z + math.tan(math.radians(c.pit_slope_deg)) * _rect_distance(x, y, c.pit_floor)
        z = np.minimum(z, cut)
        for p in c.piles:
            cy, sy = math.cos(math.radians(p.yaw_deg)), math.sin(math.radians(p.yaw_deg))
            u = ((x - p.x) * cy + (y - p.y) * sy) / p.a
            v = (-(x - p.x) * sy + (y - p.y) * cy) / p.b
            r = np.minimum(np.hypot(u, v), 1.0)
            z = z + p.height * 0.5 * (1.0 + np.cos(np.pi * r))
        return z


def _grid_axis(lo: float, hi: float, res: float, apron: float, apron_res: float) -> np.ndarray:
    inner = np.linspace(lo, hi, int(round((hi - lo) / res)) + 1)
    n_ap = max(int(math.ceil(apron / apron_res)), 0)
    left = lo - apron_res * np.arange(n_ap, 0, -1)
    right = hi + apron_res * np.arange(1, n_ap + 1)
    return np.concatenate([left, inner, right])


def _terrain_mesh(terrain: _Terrain, cfg: WorldConfig):
    import open3d as o3d

    xmin, ymin, xmax, ymax = cfg.bounds
    xs = _grid_axis(xmin, xmax, cfg.resolution_m, cfg.apron_m, cfg.apron_resolution_m)
    ys = _grid_axis(ymin, ymax, cfg.resolution_m, cfg.apron_m, cfg.apron_resolution_m)
    X, Y = np.meshgrid(xs, ys)  # rows = y
    Z = terrain.height(X, Y)
    verts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    nx = xs.size
    i, j = np.meshgrid(np.arange(ys.size - 1), np.arange(nx - 1), indexing="ij")
    v00 = (i * nx + j).ravel()
    v01 = v00 + 1
    v10 = v00 + nx
    v11 = v10 + 1
    # Counter-clockwise seen from above, so normals point up.
    tris = np.concatenate([np.column_stack([v00, v01, v11]), np.column_stack([v00, v11, v10])])
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(tris.astype(np.int32)))
    return mesh


def _place(mesh, yaw_rad: float, translation: np.ndarray):
    R = np.array([[math.cos(yaw_rad), -math.sin(yaw_rad), 0.0], [math.sin(yaw_rad), math.cos(yaw_rad), 0.0], [0.0, 0.0, 1.0]])
    mesh.rotate(R, center=np.zeros(3))
    mesh.translate(translation)
    return mesh


def _box(length: float, width: float, height: float, center_xy: tuple[float, float], z0: float, yaw: float):
    """A box centred on ``center_xy`` (long side ``length`` along the yaw direction) from z0 up."""
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_box(length, width, height)
    m.translate(np.array([-length / 2, -width / 2, 0.0]))
    return _place(m, yaw, np.array([center_xy[0], center_xy[1], z0]))


def _cylinder(radius: float, z0: float, z1: float, xy: tuple[float, float]):
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=z1 - z0, resolution=20, split=1)
    m.translate(np.array([xy[0], xy[1], 0.5 * (z0 + z1)]))  # created centred on the origin
    return m


# Heights below ground the objects are sunk to, so no gap shows at their foot.
_SINK_M = 0.3


@dataclass
class SiteWorld:
    """The generated site: mesh, truth queries and the feature geometry (ENU metres)."""

    config: WorldConfig
    frame: LocalFrame
    mesh: Any  # open3d.geometry.TriangleMesh, the whole scene
    terrain_mesh: Any  # bare earth only (terrain, pit, piles)
    object_meshes: dict[str, Any]  # 'fence', 'wall', 'poles', 'buildings', 'containers', 'machines'
    features: dict[str, Any]
    smooth_ground: Any = field(default=None, repr=False)  # analytic z(x, y) the mesh samples (smooth: for the vehicle)
    _scene: Any = field(default=None, repr=False)
    _ground_scene: Any = field(default=None, repr=False)
    _geometry_labels: dict[int, str] = field(default_factory=dict, repr=False)

    # Ray-casting scenes are built lazily: open3d scenes are not picklable.
    def scene(self):
        """The open3d RaycastingScene of the whole site (terrain + objects)."""
        if self._scene is None:
            import open3d as o3d

            s = o3d.t.geometry.RaycastingScene()
            labels = {}
            gid = s.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(self.terrain_mesh))
            labels[int(gid)] = "ground"
            for name, m in self.object_meshes.items():
                gid = s.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
                labels[int(gid)] = name
            self._scene, self._geometry_labels = s, labels
        return self._scene

    def geometry_labels(self) -> dict[int, str]:
        """Geometry id (as returned by ``scene().cast_rays``) -> 'ground' or a key of ``object_meshes``."""
        self.scene()
        return dict(self._geometry_labels)

    def _ground(self):
        if self._ground_scene is None:
            import open3d as o3d

            s = o3d.t.geometry.RaycastingScene()
            s.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(self.terrain_mesh))
            self._ground_scene = s
        return self._ground_scene

    def _cast_down(self, scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        import open3d as o3d

        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        shape = np.broadcast(x, y).shape
        xf, yf = np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()
        z0 = float(np.asarray(self.mesh.get_max_bound())[2]) + 10.0
        rays = np.zeros((xf.size, 6), dtype=np.float32)
        rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 5] = xf, yf, z0, -1.0
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        z = z0 - t  # inf -> -inf
        z[~np.isfinite(z)] = np.nan
        return z.reshape(shape)

    def ground_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bare earth ENU z (terrain, pit, piles; no fence, wall, poles, buildings...); NaN off the mesh."""
        return self._cast_down(self._ground(), x, y)

    def top_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Top surface a machine meets (incl. fence, wall, poles, blocks): vertical ray cast down onto the mesh."""
        return self._cast_down(self.scene(), x, y)

    def distance_to_surface(self, points_enu: np.ndarray) -> np.ndarray:
        """Unsigned distance (m) from ENU points to the nearest scene surface."""
        import open3d as o3d

        p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
        return self.scene().compute_distance(o3d.core.Tensor(p.astype(np.float32))).numpy().astype(np.float64)

    def features_json(self) -> dict[str, Any]:
        """The features as GeoJSON-like ENU coordinates (for world.json)."""
        from shapely.geometry import mapping

        f = self.features

        def geo(g):
            m = mapping(g)
            return {"type": m["type"], "coordinates": _lists(m["coordinates"])}

        return {
            "bounds": list(f["bounds"]),
            "pit": geo(f["pit"]),
            "pit_floor": geo(f["pit_floor"]),
            "pit_depth": f["pit_depth"],
            "piles": [{"footprint": geo(p), "height": h} for p, h in f["piles"]],
            "fence": {
                "line": geo(f["fence"].line),
                "height": f["fence"].height,
                "posts": [list(p) for p in f["fence"].posts],
                "post_radius": f["fence"].post_radius,
            },
            "wall": {"footprint": geo(f["wall"].footprint), "height": f["wall"].height},
            "poles": {"xy": [list(p) for p in f["poles"].xy], "radius": f["poles"].radius, "height": f["poles"].height},
            "blocks": [{"footprint": geo(b.footprint), "height": b.height, "kind": b.kind} for b in f["blocks"]],
            "design": {k: (geo(v) if hasattr(v, "geom_type") else v) for k, v in f["design"].items()},
        }


def _lists(c: Any) -> Any:
    if isinstance(c, (tuple, list)):
        return [_lists(v) for v in c]
    return float(c)


def build_world(config: WorldConfig | None = None) -> SiteWorld:
    """Generate the site for ``config`` (deterministic: same config -> same mesh)."""
    import open3d as o3d

    cfg = config or WorldConfig()
    terrain = _Terrain(cfg)
    tmesh = _terrain_mesh(terrain, cfg)
    zg = terrain.height  # analytic ground, for placing objects

    # Fence: posts along the line, rails between consecutive posts.
    (fx0, fy0), (fx1, fy1) = cfg.fence
    flen = math.hypot(fx1 - fx0, fy1 - fy0)
    fyaw = math.atan2(fy1 - fy0, fx1 - fx0)
    n_posts = int(round(flen / cfg.fence_post_spacing_m)) + 1
    s = np.linspace(0.0, 1.0, n_posts)
    posts = [(float(fx0 + u * (fx1 - fx0)), float(fy0 + u * (fy1 - fy0))) for u in s]
    fence = o3d.geometry.TriangleMesh()
    for px, py in posts:
        g = float(zg(np.array([px]), np.array([py]))[0])
        fence += _cylinder(cfg.fence_post_radius, g - _SINK_M, g + cfg.fence_height, (px, py))
    for (ax, ay), (bx, by) in zip(posts[:-1], posts[1:]):
        g = float(np.mean(zg(np.array([ax, bx]), np.array([ay, by]))))
        seg = math.hypot(bx - ax, by - ay)
        for h in cfg.fence_rail_heights:
            fence += _box(seg, cfg.fence_rail_size, cfg.fence_rail_size, ((ax + bx) / 2, (ay + by) / 2), g + h, fyaw)

    # Wall: a box sunk below the lowest ground under its footprint.
    wyaw = math.radians(cfg.wall_yaw_deg)
    wall_fp = rotate(
        box(-cfg.wall_length / 2, -cfg.wall_thickness / 2, cfg.wall_length / 2, cfg.wall_thickness / 2),
        wyaw,
        origin=(0, 0),
        use_radians=True,
    )
    wall_fp = translate(wall_fp, *cfg.wall_center)
    wx, wy = np.asarray(wall_fp.exterior.coords).T
    wg = zg(wx, wy)
    wall_top = float(np.mean(wg)) + cfg.wall_height
    wall_z0 = float(np.min(wg)) - _SINK_M
    wall = _box(cfg.wall_length, cfg.wall_thickness, wall_top - wall_z0, cfg.wall_center, wall_z0, wyaw)

    poles = o3d.geometry.TriangleMesh()
    for px, py in cfg.poles:
        g = float(zg(np.array([px]), np.array([py]))[0])
        poles += _cylinder(cfg.pole_radius, g - _SINK_M, g + cfg.pole_height, (px, py))

    blocks = {"building": o3d.geometry.TriangleMesh(), "container": o3d.geometry.TriangleMesh(), "machine": o3d.geometry.TriangleMesh()}
    block_info = []
    for b in cfg.blocks:
        yaw = math.radians(b.yaw_deg)
        fp = translate(rotate(box(-b.length / 2, -b.width / 2, b.length / 2, b.width / 2), yaw, origin=(0, 0), use_radians=True), b.x, b.y)
        bx, by = np.asarray(fp.exterior.coords).T
        g0 = float(np.min(zg(bx, by)))
        z0 = g0 + b.z_base - (_SINK_M if b.z_base == 0 else 0.0)
        blocks[b.kind] += _box(b.length, b.width, g0 + b.z_base + b.height - z0, (b.x, b.y), z0, yaw)
        block_info.append(BlockInfo(fp, b.z_base + b.height, b.kind))

    objects = {"fence": fence, "wall": wall, "poles": poles}
    objects.update({f"{k}s": m for k, m in blocks.items() if len(m.triangles)})
    for m in [tmesh, *objects.values()]:
        m.compute_triangle_normals()
    whole = o3d.geometry.TriangleMesh(tmesh)
    for m in objects.values():
        whole += m

    pit_floor = cfg.pit_floor.polygon()
    rim = pit_floor.buffer(cfg.pit_depth / math.tan(math.radians(cfg.pit_slope_deg)), quad_segs=8)
    piles = []
    for p in cfg.piles:
        ell = rotate(
            Polygon([(p.a * math.cos(a), p.b * math.sin(a)) for a in np.linspace(0, 2 * np.pi, 48, endpoint=False)]),
            p.yaw_deg,
            origin=(0, 0),
        )
        piles.append((translate(ell, p.x, p.y), p.height))
    features: dict[str, Any] = {
        "pit": rim,
        "pit_floor": pit_floor,
        "pit_depth": cfg.pit_depth,
        "piles": piles,
        "fence": FenceInfo(LineString(cfg.fence), cfg.fence_height, posts, cfg.fence_post_radius),
        "wall": WallInfo(wall_fp, wall_top - float(np.mean(wg))),
        "poles": PolesInfo([tuple(p) for p in cfg.poles], cfg.pole_radius, cfg.pole_height),
        "blocks": block_info,
        "bounds": tuple(cfg.bounds),
        "design": {
            "dig": cfg.design_dig.polygon(),
            "dig_depth": cfg.design_dig_depth,
            "dump": cfg.design_dump.polygon(),
            "neutral": cfg.design_neutral.polygon(),
            "nogo": rim.buffer(cfg.design_nogo_margin_m, quad_segs=2).envelope,
            "obstacle": LineString(cfg.fence),
            "survey_mark": tuple(cfg.survey_mark),
        },
    }
    frame = LocalFrame.at(cfg.origin_lat, cfg.origin_lon, cfg.origin_h)
    return SiteWorld(cfg, frame, whole, tmesh, objects, features, terrain.height)
