"""plan.json: the plan for the execution stack, following ``planning/schema/plan.schema.json``.

:func:`to_json` serialises a :class:`~planning.plan.Plan` and adds what the
execution stack needs besides the planar poses: latitude/longitude, the geodetic
heading, the ellipsoidal ground height and ECEF of every base pose, and the
pose's workspace zones as polygons; from schema 1.1.0 also each pose's dig patch
(polygon and grid cells, :mod:`planning.dig_order`). :func:`from_json` validates a document against
the schema and rebuilds the Plan (derived fields are recomputed on the next write,
so ``to_json(from_json(s)) == s`` apart from the creation time).
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from affine import Affine
from pyproj import CRS, Geod
from shapely.geometry import mapping, shape

from planning.config import PlannerConfig
from planning.dig_order.plan import cell_runs, cells_of_runs
from planning.plan import (
    PLAN_SCHEMA_VERSION,
    Area,
    BasePose,
    Cell,
    DriveDirection,
    Lane,
    Plan,
    PlanMetrics,
)
from planning.schema import plan_schema
from sitemap.errors import SitemapError
from sitemap.georef import lla_to_ecef, transformer
from sitemap.io.atomic import write_text_atomic
from sitemap.io.jsondoc import check_versioned, load_json_object
from sitemap.machine import MachineProfile

ZONE_ARC_SEGMENTS = 16  # segments per arc of a zone polygon: 0.3 % area error, compact files
_GEOD = Geod(ellps="WGS84")


# -- derived geodetic quantities ---------------------------------------------------------------


def lonlat(crs: CRS, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Site-CRS coordinates -> (lon, lat) degrees, WGS84."""
    lon, lat = transformer(crs.to_wkt(), "EPSG:4326").transform(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    return np.atleast_1d(np.asarray(lon, dtype=np.float64)), np.atleast_1d(np.asarray(lat, dtype=np.float64))


def true_headings_deg(crs: CRS, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Grid yaw (CCW from grid east) -> geodetic azimuth (deg clockwise from true north).

    Projected grids are rotated against true north by the meridian convergence (up
    to a few degrees in UTM), so the azimuth is measured geodesically between the
    pose and a point one metre ahead of it.
    """
    x, y, yaw = (np.asarray(v, dtype=np.float64) for v in (x, y, yaw))
    lon0, lat0 = lonlat(crs, x, y)
    lon1, lat1 = lonlat(crs, x + np.cos(yaw), y + np.sin(yaw))
    az, _, _ = _GEOD.inv(lon0, lat0, lon1, lat1)
    return np.mod(np.asarray(az, dtype=np.float64), 360.0)


def sample_heights(plan: Plan, elevation: np.ndarray, transform: Affine) -> None:
    """Set every base pose's ``height`` from an elevation raster (NaN = no data).

    A pose on a no-data cell takes the nearest valid cell's height (holes in a
    terrain model are small); with no valid cell at all heights stay ``None``.
    """
    if not plan.base_poses:
        return
    from scipy import ndimage

    z = np.asarray(elevation, dtype=np.float64)
    valid = np.isfinite(z)
    if not valid.any():
        for p in plan.base_poses:
            p.height = None
        return
    # Index of the nearest valid cell for every cell (Euclidean distance transform).
    _, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    xs = np.array([p.x for p in plan.base_poses])
    ys = np.array([p.y for p in plan.base_poses])
    inv = ~transform
    col, row = inv @ (xs, ys)
    row = np.clip(np.floor(row).astype(np.int64), 0, z.shape[0] - 1)
    col = np.clip(np.floor(col).astype(np.int64), 0, z.shape[1] - 1)
    h = z[ri[row, col], ci[row, col]]
    for p, hi in zip(plan.base_poses, h):
        p.height = float(hi)


# -- Plan -> dict --------------------------------------------------------------------------------


def _xy(p: tuple[float, float] | None) -> list[float] | None:
    return None if p is None else [float(p[0]), float(p[1])]


def _geom(g: Any, ndigits: int | None = None) -> dict[str, Any]:
    m = mapping(g)
    if m["type"] not in ("Polygon", "MultiPolygon"):
        raise ValueError(f"expected a polygon, got {m['type']}")

    def ring(r: Any) -> list[list[float]]:
        a = np.asarray(r, dtype=np.float64)[:, :2]
        if ndigits is not None:
            a = np.round(a, ndigits)
        return a.tolist()

    if m["type"] == "Polygon":
        return {"type": "Polygon", "coordinates": [ring(r) for r in m["coordinates"]]}
    return {"type": "MultiPolygon", "coordinates": [[ring(r) for r in poly] for poly in m["coordinates"]]}


def json_safe(v: Any) -> Any:
    """JSON-safe values: numpy scalars to Python, NaN/inf to null (JSON has neither)."""
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return json_safe(v.tolist())
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    return v


def _generator() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("sitemap")
    except PackageNotFoundError:  # running from a source tree without install
        ver = "0+unknown"
    return {"name": "sitemap", "version": ver, "created_utc": datetime.now(UTC).isoformat(timespec="seconds")}


def _poses(plan: Plan) -> list[dict[str, Any]]:
    from planning.workspace import workspace_polygons

    poses = plan.base_poses
    if not poses:
        return []
    xs = np.array([p.x for p in poses], dtype=np.float64)
    ys = np.array([p.y for p in poses], dtype=np.float64)
    yaws = np.array([p.yaw for p in poses], dtype=np.float64)
    lon, lat = lonlat(plan.crs, xs, ys)
    heading = true_headings_deg(plan.crs, xs, ys, yaws)
    h = np.array([np.nan if p.height is None else p.height for p in poses], dtype=np.float64)
    ecef = np.full((len(poses), 3), np.nan)
    known = np.isfinite(h)
    if known.any():
        ecef[known] = lla_to_ecef(lat[known], lon[known], h[known])
    flags = {z.name: (z.dig, z.dump) for z in plan.machine.zones}
    out = []
    for i, p in enumerate(poses):
        zones = workspace_polygons(plan.machine, p.x, p.y, p.yaw, resolution=ZONE_ARC_SEGMENTS)
        out.append(
            {
                "index": int(p.index),
                "x_m": float(p.x),
                "y_m": float(p.y),
                "yaw_rad": float(p.yaw),
                # 360 - tiny can round to 360.0; the schema wants [0, 360).
                "heading_true_deg": float(heading[i]) % 360.0,
                "lat_deg": float(lat[i]),
                "lon_deg": float(lon[i]),
                "height_ellipsoidal_m": float(h[i]) if known[i] else None,
                "ecef_x_m": float(ecef[i, 0]) if known[i] else None,
                "ecef_y_m": float(ecef[i, 1]) if known[i] else None,
                "ecef_z_m": float(ecef[i, 2]) if known[i] else None,
                "area_id": int(p.area_id),
                "cell_id": int(p.cell_id),
                "lane_id": int(p.lane_id),
                "drive_direction": DriveDirection(p.drive_direction).value,
                "zones": [{"name": name, "dig": bool(flags[name][0]), "dump": bool(flags[name][1]), "polygon": _geom(poly, 3)} for name, poly in zones.items()],
                **_patch(p),
            }
        )
    return out


def _patch(p: BasePose) -> dict[str, Any]:
    """The pose's dig patch (schema 1.1.0; absent when the plan has none)."""
    out: dict[str, Any] = {}
    if p.dig_patch is not None:
        out["dig_patch"] = None if p.dig_patch.is_empty else _geom(p.dig_patch)  # full precision: read back, it is the planner's own
    if p.dig_cells is not None:
        out["dig_patch_cells"] = cell_runs(p.dig_cells)
    return out


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The plan as a JSON-ready dict following the schema (not yet validated)."""
    epsg = plan.crs.to_epsg()
    t = plan.grid_transform
    doc: dict[str, Any] = {
        "schema_version": PLAN_SCHEMA_VERSION,
        "generator": _generator(),
        "site": {
            "crs": {"wkt": plan.crs.to_wkt(), "epsg": int(epsg) if epsg is not None else None},
            "grid": {
                "transform": [float(t.a), float(t.b), float(t.c), float(t.d), float(t.e), float(t.f)],
                "rows": int(plan.grid_shape[0]),
                "cols": int(plan.grid_shape[1]),
                "resolution_m": float(abs(t.a)),
            },
        },
        "machine": plan.machine.model_dump(mode="json"),
        **({"config": json_safe(plan.config.model_dump(mode="json"))} if plan.config is not None else {}),
        "areas": [
            {
                "id": int(a.id),
                "polygon": _geom(a.polygon),
                "area_m2": float(a.polygon.area),
                "theta_rad": float(a.theta),
                "main_axis_rad": float(a.main_axis),
                "cell_ids": [int(c) for c in a.cell_ids],
                "start_corner_xy_m": _xy(a.start_corner),
                "cost": json_safe(a.cost),
                "feasible_start_corners_xy_m": [_xy(c) for c in a.feasible_start_corners],
            }
            for a in plan.areas
        ],
        "cells": [
            {
                "id": int(c.id),
                "area_id": int(c.area_id),
                "polygon": _geom(c.polygon),
                "corners_xy_m": [_xy(p) for p in c.corners],
                "visit_order": int(c.visit_order),
            }
            for c in plan.cells
        ],
        "lanes": [
            {
                "id": int(ln.id),
                "area_id": int(ln.area_id),
                "cell_id": int(ln.cell_id),
                "start_xy_m": _xy(ln.start),
                "end_xy_m": _xy(ln.end),
                "length_m": float(math.dist(ln.start, ln.end)),
                "pose_ids": [int(i) for i in ln.pose_ids],
                "flipped": bool(ln.flipped),
                "dump_point_xy_m": _xy(ln.dump_point),
                "extended_m": float(ln.extended_m),
            }
            for ln in plan.lanes
        ],
        "base_poses": _poses(plan),
        "metrics": json_safe(plan.metrics.as_dict()),
        "warnings": [str(w) for w in plan.warnings],
    }
    if plan.paths is not None:
        doc["paths"] = json_safe(plan.paths)
    return doc


def validate(doc: dict[str, Any]) -> None:
    """Raise ``jsonschema.ValidationError`` unless ``doc`` follows the plan schema."""
    import jsonschema

    jsonschema.Draft202012Validator(plan_schema()).validate(doc)


def to_json(plan: Plan, validate_output: bool = True) -> str:
    """The plan as plan.json text (validated against the schema unless told not to)."""
    doc = plan_to_dict(plan)
    if validate_output:
        validate(doc)
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def write_plan_json(plan: Plan, path: str | Path) -> Path:
    path = Path(path)
    write_text_atomic(path, to_json(plan))
    return path


# -- dict -> Plan --------------------------------------------------------------------------------


def _pt(v: list[float] | None) -> tuple[float, float] | None:
    return None if v is None else (float(v[0]), float(v[1]))


def plan_from_dict(doc: dict[str, Any]) -> Plan:
    """Rebuild a Plan from a schema-valid dict (derived fields are dropped)."""
    site = doc["site"]
    g = site["grid"]
    return Plan(
        crs=CRS.from_wkt(site["crs"]["wkt"]),
        grid_transform=Affine(*g["transform"]),
        grid_shape=(int(g["rows"]), int(g["cols"])),
        machine=MachineProfile.model_validate(doc["machine"]),
        areas=[
            Area(
                id=a["id"],
                polygon=shape(a["polygon"]),
                theta=a["theta_rad"],
                main_axis=a["main_axis_rad"],
                cell_ids=list(a["cell_ids"]),
                start_corner=_pt(a["start_corner_xy_m"]),
                cost={k: (math.nan if v is None else v) for k, v in a["cost"].items()},
                feasible_start_corners=[_pt(c) for c in a["feasible_start_corners_xy_m"]],
            )
            for a in doc["areas"]
        ],
        cells=[
            Cell(
                id=c["id"],
                area_id=c["area_id"],
                polygon=shape(c["polygon"]),
                corners=[_pt(p) for p in c["corners_xy_m"]],
                visit_order=c["visit_order"],
            )
            for c in doc["cells"]
        ],
        lanes=[
            Lane(
                id=ln["id"],
                area_id=ln["area_id"],
                cell_id=ln["cell_id"],
                start=_pt(ln["start_xy_m"]),
                end=_pt(ln["end_xy_m"]),
                pose_ids=list(ln["pose_ids"]),
                flipped=ln["flipped"],
                dump_point=_pt(ln["dump_point_xy_m"]),
                extended_m=ln["extended_m"],
            )
            for ln in doc["lanes"]
        ],
        base_poses=[
            BasePose(
                index=p["index"],
                x=p["x_m"],
                y=p["y_m"],
                yaw=p["yaw_rad"],
                area_id=p["area_id"],
                cell_id=p["cell_id"],
                lane_id=p["lane_id"],
                drive_direction=DriveDirection(p["drive_direction"]),
                height=p["height_ellipsoidal_m"],
                **_patch_of(p),
            )
            for p in doc["base_poses"]
        ],
        metrics=PlanMetrics.from_dict(doc["metrics"]),
        warnings=list(doc["warnings"]),
        config=PlannerConfig.model_validate(doc["config"]) if doc.get("config") else None,
        paths=doc.get("paths"),
    )


def _patch_of(p: dict[str, Any]) -> dict[str, Any]:
    """BasePose fields of a pose's dig patch (files of schema 1.0.0 have none)."""
    out: dict[str, Any] = {}
    if "dig_patch" in p:
        out["dig_patch"] = shapely.Polygon() if p["dig_patch"] is None else shape(p["dig_patch"])
    if "dig_patch_cells" in p:
        out["dig_cells"] = cells_of_runs(p["dig_patch_cells"])
    return out


def from_json(source: str | Path) -> Plan:
    """Read plan.json (a path, or the JSON text itself), validate it, and rebuild the Plan.

    Problems a user can cause (missing file, bad JSON, schema violation, a newer
    major version) raise a one-line :class:`SitemapError`.
    """

    path: Path | None = None
    if isinstance(source, Path) or (isinstance(source, str) and not source.lstrip().startswith("{")):
        path = Path(source)
        if not path.exists():
            raise SitemapError("file not found", path)
        text = path.read_text(encoding="utf-8")
    else:
        text = str(source)
    doc = load_json_object(text, "plan.json", path)
    check_versioned(doc, PLAN_SCHEMA_VERSION, "plan", validate, path)
    return plan_from_dict(doc)
