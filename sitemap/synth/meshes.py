"""open3d meshes of the simulated site: the terrain grid and the boxes and cylinders objects are made of."""

from __future__ import annotations

import math

import numpy as np

from sitemap.synth.terrain import Terrain
from sitemap.synth.world_config import WorldConfig


def grid_axis(lo: float, hi: float, res: float, apron: float, apron_res: float) -> np.ndarray:
    inner = np.linspace(lo, hi, int(round((hi - lo) / res)) + 1)
    n_ap = max(int(math.ceil(apron / apron_res)), 0)
    left = lo - apron_res * np.arange(n_ap, 0, -1)
    right = hi + apron_res * np.arange(1, n_ap + 1)
    return np.concatenate([left, inner, right])


def terrain_mesh(terrain: Terrain, cfg: WorldConfig):
    import open3d as o3d

    xmin, ymin, xmax, ymax = cfg.bounds
    xs = grid_axis(xmin, xmax, cfg.resolution_m, cfg.apron_m, cfg.apron_resolution_m)
    ys = grid_axis(ymin, ymax, cfg.resolution_m, cfg.apron_m, cfg.apron_resolution_m)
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


def place(mesh, yaw_rad: float, translation: np.ndarray):
    R = np.array([[math.cos(yaw_rad), -math.sin(yaw_rad), 0.0], [math.sin(yaw_rad), math.cos(yaw_rad), 0.0], [0.0, 0.0, 1.0]])
    mesh.rotate(R, center=np.zeros(3))
    mesh.translate(translation)
    return mesh


def box_mesh(length: float, width: float, height: float, center_xy: tuple[float, float], z0: float, yaw: float):
    """A box centred on ``center_xy`` (long side ``length`` along the yaw direction) from z0 up."""
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_box(length, width, height)
    m.translate(np.array([-length / 2, -width / 2, 0.0]))
    return place(m, yaw, np.array([center_xy[0], center_xy[1], z0]))


def cylinder_mesh(radius: float, z0: float, z1: float, xy: tuple[float, float]):
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=z1 - z0, resolution=20, split=1)
    m.translate(np.array([xy[0], xy[1], 0.5 * (z0 + z1)]))  # created centred on the origin
    return m
