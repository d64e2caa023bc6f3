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
from typing import Any, NamedTuple

import numpy as np
from shapely.affinity import rotate, translate
from shapely.geometry import LineString, Polygon, box

from sitemap.georef import LocalFrame
from sitemap.synth.meshes import box_mesh, cylinder_mesh, terrain_mesh
from sitemap.synth.terrain import Terrain
from sitemap.synth.world_config import BlockConfig, PileConfig, Rect, WorldConfig

__all__ = ["BlockConfig", "PileConfig", "Rect", "SiteWorld", "WorldConfig", "build_world"]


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
    terrain = Terrain(cfg)
    tmesh = terrain_mesh(terrain, cfg)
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
        fence += cylinder_mesh(cfg.fence_post_radius, g - _SINK_M, g + cfg.fence_height, (px, py))
    for (ax, ay), (bx, by) in zip(posts[:-1], posts[1:]):
        g = float(np.mean(zg(np.array([ax, bx]), np.array([ay, by]))))
        seg = math.hypot(bx - ax, by - ay)
        for h in cfg.fence_rail_heights:
            fence += box_mesh(seg, cfg.fence_rail_size, cfg.fence_rail_size, ((ax + bx) / 2, (ay + by) / 2), g + h, fyaw)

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
    wall = box_mesh(cfg.wall_length, cfg.wall_thickness, wall_top - wall_z0, cfg.wall_center, wall_z0, wyaw)

    poles = o3d.geometry.TriangleMesh()
    for px, py in cfg.poles:
        g = float(zg(np.array([px]), np.array([py]))[0])
        poles += cylinder_mesh(cfg.pole_radius, g - _SINK_M, g + cfg.pole_height, (px, py))

    blocks = {"building": o3d.geometry.TriangleMesh(), "container": o3d.geometry.TriangleMesh(), "machine": o3d.geometry.TriangleMesh()}
    block_info = []
    for b in cfg.blocks:
        yaw = math.radians(b.yaw_deg)
        fp = translate(rotate(box(-b.length / 2, -b.width / 2, b.length / 2, b.width / 2), yaw, origin=(0, 0), use_radians=True), b.x, b.y)
        bx, by = np.asarray(fp.exterior.coords).T
        g0 = float(np.min(zg(bx, by)))
        z0 = g0 + b.z_base - (_SINK_M if b.z_base == 0 else 0.0)
        blocks[b.kind] += box_mesh(b.length, b.width, g0 + b.z_base + b.height - z0, (b.x, b.y), z0, yaw)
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
