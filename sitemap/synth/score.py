"""Registration output scored against a simulated survey's truth (tests and benchmarks).

* ATE: RMSE of the sweep positions against the true ones (ECEF, no alignment);
* map: distance of every map point to the true surface mesh (RMS, 95th percentile);
* DEM ground: ``rasterize`` the map over the site, the ``ground`` band against the true bare
  earth (``world.ground_height``) over the site's cells that hold points and show bare ground
  (elevation within 5 cm of ground): none filled, none under an object.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def site_bounds(world, crs) -> tuple[float, float, float, float]:
    """Bounding box, in ``crs``, of the site's ENU bounds."""
    from pyproj import CRS, Transformer

    x0, y0, x1, y1 = world.features["bounds"]
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    e = world.frame.enu_to_ecef(corners)
    X, Y, _ = Transformer.from_crs(CRS.from_epsg(4978), crs.to_3d(), always_xy=True).transform(e[:, 0], e[:, 1], e[:, 2])
    return float(np.min(X)), float(np.min(Y)), float(np.max(X)), float(np.max(Y))


def dem_ground_error(map_ecef: np.ndarray, world, work: Path) -> dict:
    """``rasterize`` the map (written to ``work``) over the site; the ground band against the true bare earth."""
    from pyproj import CRS, Transformer

    from sitemap.io.map_laz import write_map_laz
    from sitemap.raster.rasterize import rasterize

    laz = Path(work) / "scored_map.laz"
    write_map_laz(laz, map_ecef)
    crs = CRS.from_epsg(32632)
    try:
        grid = rasterize(laz, workers=1, bounds=site_bounds(world, crs)).grid
    finally:
        laz.unlink()
    X, Y = grid.cell_centers()
    g = np.asarray(grid["ground"], np.float64)
    el = np.asarray(grid["elevation"], np.float64)
    cnt = np.asarray(grid["count"], np.float64)
    t = Transformer.from_crs(grid.crs.to_3d(), CRS.from_epsg(4978), always_xy=True)
    ex, ey, ez = t.transform(X.ravel(), Y.ravel(), np.nan_to_num(g.ravel()))
    enu = world.frame.ecef_to_enu(np.column_stack([ex, ey, ez]))
    truth = world.ground_height(enu[:, 0], enu[:, 1])
    x0, y0, x1, y1 = world.features["bounds"]
    inside = (enu[:, 0] >= x0) & (enu[:, 0] <= x1) & (enu[:, 1] >= y0) & (enu[:, 1] <= y1)
    bare = (np.isfinite(g) & np.isfinite(el) & (cnt > 0) & (np.abs(el - g) < 0.05)).ravel() & inside & np.isfinite(truth)
    err = enu[bare, 2] - truth[bare]
    return {"ground_rmse_m": float(np.sqrt(np.mean(err**2))), "ground_median_abs_m": float(np.median(np.abs(err))), "ground_cells": int(bare.sum())}


def registration_errors(truth, sweep_times: np.ndarray, poses_ecef: np.ndarray, map_ecef: np.ndarray, work: Path | None = None) -> dict:
    """ATE, map distance and (with ``work``, a scratch directory) DEM ground errors, in metres."""
    world = truth.world
    idx = np.searchsorted(truth.times, sweep_times)
    if not np.allclose(truth.times[idx], sweep_times):
        raise ValueError("sweep times are not the survey's")
    e = np.linalg.norm(poses_ecef[:, :3, 3] - truth.trajectory_ecef.positions[idx], axis=1)
    d = world.distance_to_surface(world.frame.ecef_to_enu(map_ecef))
    out = {
        "ate_rmse_m": float(np.sqrt(np.mean(e**2))),
        "ate_max_m": float(e.max()),
        "map_rms_m": float(np.sqrt(np.mean(d**2))),
        "map_p95_m": float(np.percentile(d, 95)),
        "map_points": len(map_ecef),
    }
    if work is not None:
        out.update(dem_ground_error(map_ecef, world, work))
    return out
