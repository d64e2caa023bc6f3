"""plan.geojson: the plan for GIS review (QGIS), in WGS84 longitude/latitude (RFC 7946).

One FeatureCollection; every feature's ``kind`` property says what it is:
``area``, ``cell``, ``lane``, ``base_pose`` (Point, with yaw and geodetic heading),
``path`` (the base poses in execution order), ``zone`` (a pose's workspace zone)
and ``dump_point``. Site-CRS coordinates are kept in the properties (``x_m``,
``y_m``) so nothing is lost to the reprojection.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, mapping

from planning.io.plan_json import ZONE_ARC_SEGMENTS, json_safe, true_headings_deg
from planning.plan import PLAN_SCHEMA_VERSION, Plan
from sitemap.georef import transformer
from sitemap.io.atomic import write_text_atomic

LONLAT_DIGITS = 9  # 1e-9 deg ~ 0.1 mm: below any survey accuracy


def _to_lonlat(plan: Plan):
    t = transformer(plan.crs.to_wkt(), "EPSG:4326")

    def fn(xy: np.ndarray) -> np.ndarray:
        lon, lat = t.transform(xy[:, 0], xy[:, 1])
        return np.round(np.column_stack([lon, lat]), LONLAT_DIGITS)

    def project(geom):
        g = shapely.transform(geom, fn)
        # RFC 7946 §3.1.6: exterior rings counter-clockwise, holes clockwise.
        return shapely.orient_polygons(g) if g.geom_type in ("Polygon", "MultiPolygon") else g

    return project


def _feature(geom, props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": mapping(geom), "properties": props}


def _leg_features(plan: Plan, project) -> list[dict[str, Any]]:
    """The navigation paths (paths.json) as lines, one per run of one direction:
    forward green, reverse red (paper Fig. 16)."""
    from planning.io.paths_json import runs

    out = []
    for leg in plan.legs:
        for rev, pts in runs(leg):
            props = {"kind": "leg", "from": leg["from"], "to": leg["to"], "reverse": rev, "stroke": "#d62728" if rev else "#2ca02c"}
            out.append(_feature(project(LineString(pts)), props))
    return out


def plan_to_geojson(plan: Plan, zones: bool = True) -> dict[str, Any]:
    """The plan as a GeoJSON FeatureCollection dict (``zones=False`` leaves out the workspace zones)."""
    from planning.workspace import workspace_polygons

    project = _to_lonlat(plan)
    feats: list[dict[str, Any]] = []
    for a in plan.areas:
        feats.append(
            _feature(
                project(a.polygon),
                {"kind": "area", "area_id": a.id, "area_m2": a.polygon.area, "theta_rad": a.theta, "main_axis_rad": a.main_axis, "n_cells": len(a.cell_ids)},
            )
        )
    for c in plan.cells:
        feats.append(_feature(project(c.polygon), {"kind": "cell", "cell_id": c.id, "area_id": c.area_id, "visit_order": c.visit_order}))
    for ln in plan.lanes:
        feats.append(
            _feature(
                project(LineString([ln.start, ln.end])),
                {
                    "kind": "lane",
                    "lane_id": ln.id,
                    "area_id": ln.area_id,
                    "cell_id": ln.cell_id,
                    "n_poses": len(ln.pose_ids),
                    "flipped": ln.flipped,
                    "extended_m": ln.extended_m,
                },
            )
        )
        if ln.dump_point is not None:
            feats.append(_feature(project(Point(ln.dump_point)), {"kind": "dump_point", "lane_id": ln.id, "x_m": ln.dump_point[0], "y_m": ln.dump_point[1]}))
    poses = plan.base_poses
    if poses:
        xs = np.array([p.x for p in poses])
        ys = np.array([p.y for p in poses])
        heading = true_headings_deg(plan.crs, xs, ys, np.array([p.yaw for p in poses]))
        if len(poses) >= 2:
            feats.append(_feature(project(LineString(np.column_stack([xs, ys]))), {"kind": "path", "n_poses": len(poses)}))
        for p, hd in zip(poses, heading):
            feats.append(
                _feature(
                    project(Point(p.x, p.y)),
                    {
                        "kind": "base_pose",
                        "index": p.index,
                        "x_m": p.x,
                        "y_m": p.y,
                        "yaw_rad": p.yaw,
                        "heading_true_deg": float(hd) % 360.0,
                        "height_ellipsoidal_m": p.height,
                        "area_id": p.area_id,
                        "cell_id": p.cell_id,
                        "lane_id": p.lane_id,
                        "drive_direction": str(p.drive_direction),
                    },
                )
            )
        if zones:
            flags = {z.name: z for z in plan.machine.zones}
            for p in poses:
                for name, poly in workspace_polygons(plan.machine, p.x, p.y, p.yaw, resolution=ZONE_ARC_SEGMENTS).items():
                    feats.append(
                        _feature(project(poly), {"kind": "zone", "pose_index": p.index, "zone": name, "dig": flags[name].dig, "dump": flags[name].dump})
                    )
    feats += _leg_features(plan, project)
    epsg = plan.crs.to_epsg()
    return {
        "type": "FeatureCollection",
        "name": "sitemap plan",
        # Foreign members (RFC 7946 §6.1): where the properties' x_m/y_m live.
        "plan_schema_version": PLAN_SCHEMA_VERSION,
        "site_crs": f"EPSG:{epsg}" if epsg is not None else plan.crs.to_wkt(),
        "features": feats,
    }


def write_plan_geojson(plan: Plan, path: str | Path, zones: bool = True) -> Path:
    path = Path(path)
    write_text_atomic(path, json.dumps(json_safe(plan_to_geojson(plan, zones)), allow_nan=False) + "\n")
    return path
