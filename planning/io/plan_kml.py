"""plan.kml: the plan for Google Earth (simplekml).

Folders: dig areas, cells (coloured by visit order), lanes, the pose path, base poses
(arrows turned to the machine's geodetic heading), dump points, and the workspace
zones of every pose (hidden by default: thousands of polygons clutter the view).
Geometry is clamped to the ground; Google Earth draws it on its own terrain.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import simplekml
from matplotlib import colormaps

from planning.io.plan_json import ZONE_ARC_SEGMENTS, lonlat, true_headings_deg
from planning.plan import Plan
from sitemap.io.atomic import atomic_path

ARROW_ICON = "http://earth.google.com/images/kml-icons/track-directional/track-0.png"  # points north at heading 0
ZONE_COLOURS = {"front": (220, 40, 40), "front_left": (240, 150, 30), "front_right": (240, 150, 30), "back_left": (60, 110, 230), "back_right": (60, 110, 230)}


def _kml_colour(rgb: tuple[float, float, float], alpha: int) -> str:
    r, g, b = (int(round(c)) for c in rgb)
    return simplekml.Color.rgb(r, g, b, alpha)


def _rings(plan: Plan, poly) -> list[tuple[list[tuple[float, float]], list[list[tuple[float, float]]]]]:
    """(outer, holes) rings in lon/lat for each part of a (multi)polygon."""
    parts = getattr(poly, "geoms", [poly])
    out = []
    for part in parts:
        rings = [np.asarray(part.exterior.coords)] + [np.asarray(r.coords) for r in part.interiors]
        ll = []
        for r in rings:
            lon, lat = lonlat(plan.crs, r[:, 0], r[:, 1])
            ll.append(list(zip(lon.tolist(), lat.tolist())))
        out.append((ll[0], ll[1:]))
    return out


def _polygon(folder: simplekml.Folder, plan: Plan, poly, name: str, fill: str, line: str, description: str = "") -> None:
    for outer, holes in _rings(plan, poly):
        pg = folder.newpolygon(name=name, outerboundaryis=outer, innerboundaryis=holes, description=description)
        pg.altitudemode = simplekml.AltitudeMode.clamptoground
        pg.style.polystyle.color = fill
        pg.style.linestyle.color = line
        pg.style.linestyle.width = 1.5


def _add_areas(kml: simplekml.Kml, plan: Plan) -> None:
    f_areas = kml.newfolder(name="Dig areas")
    for a in plan.areas:
        _polygon(
            f_areas,
            plan,
            a.polygon,
            f"area {a.id}",
            _kml_colour((120, 80, 40), 50),
            _kml_colour((90, 50, 20), 255),
            f"{a.polygon.area:.1f} m², θ = {a.theta:.3f} rad",
        )


def _add_cells(kml: simplekml.Kml, plan: Plan) -> None:
    f_cells = kml.newfolder(name="Cells")
    cmap = colormaps["tab20"]
    for c in plan.cells:
        rgb = tuple(255 * v for v in cmap((max(c.visit_order, 0) % 20) / 20)[:3])
        _polygon(f_cells, plan, c.polygon, f"cell {c.id} (order {c.visit_order})", _kml_colour(rgb, 110), _kml_colour(rgb, 255))


def _add_lanes(kml: simplekml.Kml, plan: Plan) -> None:
    f_lanes = kml.newfolder(name="Lanes")
    for ln in plan.lanes:
        lon, lat = lonlat(plan.crs, np.array([ln.start[0], ln.end[0]]), np.array([ln.start[1], ln.end[1]]))
        ls = f_lanes.newlinestring(name=f"lane {ln.id}", coords=list(zip(lon.tolist(), lat.tolist())))
        ls.description = (
            f"cell {ln.cell_id}, {len(ln.pose_ids)} poses"
            + (", flipped" if ln.flipped else "")
            + (f", extended {ln.extended_m:.1f} m" if ln.extended_m else "")
        )
        ls.altitudemode = simplekml.AltitudeMode.clamptoground
        ls.style.linestyle.color = _kml_colour((255, 255, 255), 255)
        ls.style.linestyle.width = 3


def _add_poses(kml: simplekml.Kml, plan: Plan, zones: bool) -> None:
    """The pose path, the base poses (arrows at the true heading) and, if ``zones``, their workspace zones."""
    poses = plan.base_poses
    if not poses:
        return
    xs = np.array([p.x for p in poses])
    ys = np.array([p.y for p in poses])
    lon, lat = lonlat(plan.crs, xs, ys)
    heading = true_headings_deg(plan.crs, xs, ys, np.array([p.yaw for p in poses]))
    if len(poses) >= 2:
        path = kml.newfolder(name="Pose path").newlinestring(name="execution order", coords=list(zip(lon.tolist(), lat.tolist())))
        path.altitudemode = simplekml.AltitudeMode.clamptoground
        path.style.linestyle.color = _kml_colour((255, 220, 0), 200)
        path.style.linestyle.width = 1.5
    f_poses = kml.newfolder(name="Base poses")
    for p, lo, la, hd in zip(poses, lon, lat, heading):
        pt = f_poses.newpoint(name=str(p.index), coords=[(float(lo), float(la))])
        pt.style = simplekml.Style()
        pt.style.iconstyle.icon.href = ARROW_ICON
        pt.style.iconstyle.scale = 0.8
        pt.style.iconstyle.heading = float(hd)
        pt.style.labelstyle.scale = 0.6
        h = "unknown" if p.height is None else f"{p.height:.2f} m"
        pt.description = (
            f"lane {p.lane_id}, cell {p.cell_id}, area {p.area_id}; heading {hd:.1f}° true; ground height {h} (ellipsoidal); next: {p.drive_direction}"
        )
    if zones:
        _add_zones(kml, plan)


def _add_zones(kml: simplekml.Kml, plan: Plan) -> None:
    """Every pose's workspace zones, hidden by default."""
    from planning.workspace import workspace_polygons

    f_zones = kml.newfolder(name="Workspace zones")
    f_zones.visibility = 0
    for p in plan.base_poses:
        fp = f_zones.newfolder(name=f"pose {p.index}")
        fp.visibility = 0
        for name, poly in workspace_polygons(plan.machine, p.x, p.y, p.yaw, resolution=ZONE_ARC_SEGMENTS).items():
            rgb = ZONE_COLOURS.get(name, (128, 128, 128))
            for outer, holes in _rings(plan, poly):
                pg = fp.newpolygon(name=name, outerboundaryis=outer, innerboundaryis=holes)
                pg.visibility = 0
                pg.altitudemode = simplekml.AltitudeMode.clamptoground
                pg.style.polystyle.color = _kml_colour(rgb, 70)
                pg.style.linestyle.color = _kml_colour(rgb, 200)


def _add_legs(kml: simplekml.Kml, plan: Plan) -> None:
    from planning.io.paths_json import runs

    f_legs = kml.newfolder(name="Navigation paths (forward green, reverse red)")
    for leg in plan.legs:
        for rev, pts in runs(leg):
            a = np.asarray(pts, dtype=np.float64)
            lo, la = lonlat(plan.crs, a[:, 0], a[:, 1])
            ls = f_legs.newlinestring(name=f"{leg['from']} -> {leg['to']} {'reverse' if rev else 'forward'}", coords=list(zip(lo.tolist(), la.tolist())))
            ls.altitudemode = simplekml.AltitudeMode.clamptoground
            ls.style.linestyle.color = _kml_colour((214, 39, 40) if rev else (44, 160, 44), 255)
            ls.style.linestyle.width = 2.0


def _add_dumps(kml: simplekml.Kml, plan: Plan) -> None:
    dumps = [ln for ln in plan.lanes if ln.dump_point is not None]
    if not dumps:
        return
    f_dump = kml.newfolder(name="Dump points")
    lon, lat = lonlat(plan.crs, np.array([ln.dump_point[0] for ln in dumps]), np.array([ln.dump_point[1] for ln in dumps]))
    for ln, lo, la in zip(dumps, lon, lat):
        pt = f_dump.newpoint(name=f"dump (lane {ln.id})", coords=[(float(lo), float(la))])
        pt.style.iconstyle.icon.href = "http://maps.google.com/mapfiles/kml/shapes/triangle.png"
        pt.style.iconstyle.color = _kml_colour((60, 110, 230), 255)


def plan_to_kml(plan: Plan, zones: bool = True) -> simplekml.Kml:
    """Build the KML document (``zones=False`` leaves out the per-pose workspace zones)."""
    kml = simplekml.Kml(name="sitemap plan")
    doc_desc = f"{len(plan.areas)} dig area(s), {len(plan.cells)} cell(s), {len(plan.lanes)} lane(s), {len(plan.base_poses)} base pose(s)"
    kml.document.description = doc_desc
    # Folder order is the order Google Earth lists them in.
    _add_areas(kml, plan)
    _add_cells(kml, plan)
    _add_lanes(kml, plan)
    _add_poses(kml, plan, zones)
    if plan.legs:
        _add_legs(kml, plan)
    _add_dumps(kml, plan)
    return kml


def write_plan_kml(plan: Plan, path: str | Path, zones: bool = True) -> Path:
    path = Path(path)
    kml = plan_to_kml(plan, zones)
    with atomic_path(path) as tmp:
        tmp.write_text(kml.kml(), encoding="utf-8")
    return path
