"""plan.png: a top view of the plan in the style of the paper's Fig. 9 and 22.

Dig areas and their Boustrophedon cells (coloured, labelled with the visit order),
lanes with their driving direction, base poses (footprint and heading), the
workspace sectors of the first pose of every lane (all zones) and the front zone of
every pose, dump points and - when the site grid is given - the mask's dump,
no-go and no-dump areas underneath, in the project's one mask palette (paper Fig. 4).
Axes are metres from the plan's lower-left corner in the site CRS; the axis labels
print that origin and the CRS.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, PathPatch
from matplotlib.path import Path as MplPath
from shapely.geometry.base import BaseGeometry

from planning.plan import Plan
from sitemap.grid import SiteGrid
from sitemap.io.atomic import atomic_path
from sitemap.layers.palette import COLORS, LABELS

# Mask codes (CONTRACTS.md §4) -> (label, colour): the one palette of the project
# (paper Fig. 4, shared with site.png and site_layers.kml); 0 (outside) stays transparent.
MASK_COLOURS = {int(code): (LABELS[code], colour) for code, colour in COLORS.items()}
ZONE_COLOURS = {"front": "#d62728", "front_left": "#ff7f0e", "front_right": "#ff7f0e", "back_left": "#1f77b4", "back_right": "#1f77b4"}
LANE_COLOUR = "#2c3e50"
DRIVE_COLOUR = "#17a2b8"
FLIPPED_COLOUR = "#9467bd"
MAX_FRONT_ZONES = 600  # above this many poses the per-pose front zones only blur the figure


FORWARD_COLOUR, REVERSE_COLOUR = "#2ca02c", "#d62728"  # paper Fig. 16


def _path(geom: BaseGeometry, ox: float, oy: float) -> MplPath:
    verts: list[np.ndarray] = []
    codes: list[np.ndarray] = []
    for poly in getattr(geom, "geoms", [geom]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)[:, :2] - (ox, oy)
            c = np.full(len(xy), MplPath.LINETO, dtype=np.uint8)
            c[0] = MplPath.MOVETO
            c[-1] = MplPath.CLOSEPOLY
            verts.append(xy)
            codes.append(c)
    if not verts:
        return MplPath(np.zeros((1, 2)), [MplPath.MOVETO])
    return MplPath(np.vstack(verts), np.concatenate(codes))


def _extent(plan: Plan, obstacles: BaseGeometry | None, site: SiteGrid | None = None) -> tuple[float, float, float, float]:
    xs: list[float] = []
    ys: list[float] = []
    if site is not None and "excavation_mask" in site:
        # Whatever the design marks (dump areas, fences) belongs in the picture.
        r, c = np.nonzero(np.nan_to_num(np.asarray(site["excavation_mask"], dtype=float)) > 0)
        if len(r):
            x, y = site.xy(np.array([r.min(), r.max()]), np.array([c.min(), c.max()]))
            h = site.resolution / 2
            xs += [float(x.min()) - h, float(x.max()) + h]
            ys += [float(y.min()) - h, float(y.max()) + h]
    for g in [a.polygon for a in plan.areas] + ([obstacles] if obstacles is not None and not obstacles.is_empty else []):
        b = g.bounds
        xs += [b[0], b[2]]
        ys += [b[1], b[3]]
    r = plan.machine.r_max
    for p in plan.base_poses:
        xs += [p.x - r, p.x + r]
        ys += [p.y - r, p.y + r]
    for ln in plan.lanes:
        for q in (ln.start, ln.end, ln.dump_point):
            if q is not None:
                xs.append(q[0])
                ys.append(q[1])
    if not xs:
        t = plan.grid_transform
        rows, cols = plan.grid_shape
        return t.c, t.f + t.e * rows, t.c + t.a * cols, t.f
    return min(xs), min(ys), max(xs), max(ys)


def _draw_site(ax, site: SiteGrid, ox: float, oy: float, handles: list) -> None:
    """The site mask's classes and the occupied cells underneath the plan."""
    mask = np.asarray(site["excavation_mask"]).astype(np.int16)
    codes = sorted(c for c in MASK_COLOURS if (mask == c).any())
    if codes:
        img = np.full(mask.shape, np.nan)
        for i, c in enumerate(codes):
            img[mask == c] = i
        b = site.bounds
        ax.imshow(
            img,
            cmap=ListedColormap([MASK_COLOURS[c][1] for c in codes]),
            vmin=-0.5,
            vmax=len(codes) - 0.5,
            extent=(b[0] - ox, b[2] - ox, b[1] - oy, b[3] - oy),
            origin="upper",
            interpolation="nearest",
            zorder=0,
        )
        handles += [Patch(color=MASK_COLOURS[c][1], label=MASK_COLOURS[c][0]) for c in codes]
    if "occupancy" in site:
        occ = np.asarray(site["occupancy"], dtype=float)
        if np.nanmax(occ, initial=0) > 0:
            b = site.bounds
            ax.imshow(
                np.where(occ > 0, 1.0, np.nan),
                cmap=ListedColormap(["#555555"]),
                extent=(b[0] - ox, b[2] - ox, b[1] - oy, b[3] - oy),
                origin="upper",
                interpolation="nearest",
                zorder=0.5,
            )
            handles.append(Patch(color="#555555", label="occupied"))


def _draw_obstacles(ax, obstacles: BaseGeometry, ox: float, oy: float, handles: list) -> None:
    ax.add_patch(PathPatch(_path(obstacles, ox, oy), facecolor="#777777", edgecolor="black", hatch="//", lw=0.8, zorder=1))
    handles.append(Patch(facecolor="#777777", hatch="//", label="obstacle"))


def _draw_cells_and_areas(ax, plan: Plan, ox: float, oy: float, handles: list) -> None:
    """Cells coloured and labelled by visit order, dig areas outlined."""
    cmap = colormaps["tab20"]
    for c in plan.cells:
        col = cmap((max(c.visit_order, 0) % 20) / 20)
        ax.add_patch(PathPatch(_path(c.polygon, ox, oy), facecolor=(*col[:3], 0.35), edgecolor=col, lw=0.8, zorder=2))
        if not c.polygon.is_empty:
            pt = c.polygon.representative_point()
            ax.text(pt.x - ox, pt.y - oy, str(c.visit_order), ha="center", va="center", fontsize=8, weight="bold", zorder=6)
    for a in plan.areas:
        ax.add_patch(PathPatch(_path(a.polygon, ox, oy), facecolor="none", edgecolor="black", lw=1.5, zorder=3))
    handles.append(Patch(facecolor="none", edgecolor="black", label="dig area (cells: visit order)"))


def _draw_front_zones(ax, plan: Plan, ox: float, oy: float) -> None:
    """Every pose's front zone, faint (left out above MAX_FRONT_ZONES poses)."""
    from planning.workspace import zone_polygon

    poses = plan.base_poses
    if len(poses) <= MAX_FRONT_ZONES:
        front = plan.machine.zone("front") if any(z.name == "front" for z in plan.machine.zones) else None
        if front is not None:
            for p in poses:
                ax.add_patch(
                    PathPatch(_path(zone_polygon(front, p.x, p.y, p.yaw, 16), ox, oy), facecolor=(0.84, 0.15, 0.16, 0.06), edgecolor="none", zorder=3.5)
                )


def _draw_lanes(ax, plan: Plan, ox: float, oy: float) -> None:
    """Lanes, the workspace zones of each lane's first pose, dump points."""
    from planning.workspace import workspace_polygons

    by_index = {p.index: p for p in plan.base_poses}
    for ln in plan.lanes:
        first = by_index.get(ln.pose_ids[0]) if ln.pose_ids else None
        if first is not None:
            for name, poly in workspace_polygons(plan.machine, first.x, first.y, first.yaw, 24).items():
                ax.add_patch(PathPatch(_path(poly, ox, oy), facecolor="none", edgecolor=ZONE_COLOURS.get(name, "grey"), lw=0.9, ls="--", zorder=4))
        ax.plot(
            [ln.start[0] - ox, ln.end[0] - ox],
            [ln.start[1] - oy, ln.end[1] - oy],
            color=LANE_COLOUR if not ln.flipped else FLIPPED_COLOUR,
            lw=2.0,
            alpha=0.6,
            solid_capstyle="butt",
            zorder=4.5,
        )
        if ln.dump_point is not None:
            ax.plot([ln.dump_point[0] - ox], [ln.dump_point[1] - oy], marker="v", color="#1f3f9f", ms=7, zorder=7)


def _draw_poses(ax, plan: Plan, ox: float, oy: float) -> None:
    """The drive from stand to stand, footprints and headings of the base poses, the first pose."""
    from planning.workspace import footprint_polygon

    poses = plan.base_poses
    if not poses:
        return
    xs = np.array([p.x for p in poses]) - ox
    ys = np.array([p.y for p in poses]) - oy
    ax.plot(xs, ys, color=DRIVE_COLOUR, lw=0.6, zorder=5)
    if len(poses) <= MAX_FRONT_ZONES and not plan.legs:  # the drive from stand to stand (the legs' paths replace it)
        for a, b in zip(poses, poses[1:]):
            ax.annotate(
                "",
                xy=(b.x - ox, b.y - oy),
                xytext=(a.x - ox, a.y - oy),
                arrowprops=dict(arrowstyle="-|>", color=DRIVE_COLOUR, lw=1.0, shrinkA=1, shrinkB=1, mutation_scale=9),
                zorder=6.5,
            )
    for p in poses:
        ax.add_patch(
            PathPatch(_path(footprint_polygon(plan.machine, p.x, p.y, p.yaw, margin=False), ox, oy), facecolor="none", edgecolor="#333333", lw=0.4, zorder=5)
        )
    L = 0.4 * plan.machine.footprint.length
    ax.quiver(
        xs,
        ys,
        np.cos([p.yaw for p in poses]) * L,
        np.sin([p.yaw for p in poses]) * L,
        angles="xy",
        scale_units="xy",
        scale=1,
        color="black",
        width=0.0025,
        zorder=6,
    )
    ax.plot(xs[:1], ys[:1], "o", color="#2ca02c", ms=6, zorder=7)


def _draw_legs(ax, plan: Plan, ox: float, oy: float, handles: list) -> None:
    """The navigation paths, forward and reverse runs in their own colours."""
    from planning.io.paths_json import runs

    for leg in plan.legs:
        for rev, pts in runs(leg):
            a = np.asarray(pts, dtype=np.float64)
            ax.plot(a[:, 0] - ox, a[:, 1] - oy, color=REVERSE_COLOUR if rev else FORWARD_COLOUR, lw=1.4, zorder=6.8)
    handles += [
        Line2D([], [], color=FORWARD_COLOUR, lw=1.1, label="navigation path, forward"),
        Line2D([], [], color=REVERSE_COLOUR, lw=1.1, label="navigation path, reverse"),
    ]


def _static_handles() -> list:
    """Legend entries of the layers every figure has."""
    return [
        Line2D([], [], color=LANE_COLOUR, lw=2, alpha=0.6, label="lane"),
        Line2D([], [], color=FLIPPED_COLOUR, lw=2, alpha=0.6, label="flipped last lane"),
        Line2D([], [], color=DRIVE_COLOUR, lw=1.0, marker=">", label="drive, stand to stand"),
        Line2D([], [], color="black", marker=r"$\uparrow$", ls="none", label="base pose (heading) + footprint"),
        Line2D([], [], color="#2ca02c", marker="o", ls="none", label="first pose"),
        Line2D([], [], color=ZONE_COLOURS["front"], ls="--", label="front (dig) zone"),
        Line2D([], [], color=ZONE_COLOURS["front_left"], ls="--", label="front-side (dig/dump) zones"),
        Line2D([], [], color=ZONE_COLOURS["back_left"], ls="--", label="back (dump) zones"),
        Line2D([], [], color="#1f3f9f", marker="v", ls="none", label="dump point"),
    ]


def _label_axes(ax, plan: Plan, ox: float, oy: float, w: float, h: float, title: str | None, handles: list) -> None:
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    epsg = plan.crs.to_epsg() if plan.crs is not None else None
    crs = f"EPSG:{epsg}" if epsg else (plan.crs.name if plan.crs is not None else "site CRS")
    # Axes are offsets from (ox, oy); the labels print it, whatever the title says.
    ax.set_xlabel(f"x [m] from {ox:.1f} ({crs})")
    ax.set_ylabel(f"y [m] from {oy:.1f}")
    ax.set_title(
        title or f"{len(plan.base_poses)} base poses, {len(plan.lanes)} lanes, {len(plan.cells)} cells  (origin {ox:.1f}, {oy:.1f} in {crs})", fontsize=9
    )
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)


def render_plan(plan: Plan, site: SiteGrid | None = None, obstacles: BaseGeometry | None = None, title: str | None = None) -> Figure:
    """The figure (not yet saved). ``obstacles``: extra geometry drawn hatched (benchmark sites)."""
    x0, y0, x1, y1 = _extent(plan, obstacles, site)
    pad = 2.0
    x0, y0, x1, y1 = x0 - pad, y0 - pad, x1 + pad, y1 + pad
    ox, oy = x0, y0
    w, h = x1 - x0, y1 - y0
    scale = 10.0 / max(w, h, 1.0)
    fig = Figure(figsize=(max(4.0, w * scale) + 2.5, max(4.0, h * scale) + 0.8), dpi=150)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    handles: list = []
    # Layers in drawing order (the legend lists them in the same order).
    if site is not None and "excavation_mask" in site:
        _draw_site(ax, site, ox, oy, handles)
    if obstacles is not None and not obstacles.is_empty:
        _draw_obstacles(ax, obstacles, ox, oy, handles)
    _draw_cells_and_areas(ax, plan, ox, oy, handles)
    _draw_front_zones(ax, plan, ox, oy)
    _draw_lanes(ax, plan, ox, oy)
    _draw_poses(ax, plan, ox, oy)
    if plan.legs:
        _draw_legs(ax, plan, ox, oy, handles)
    handles += _static_handles()
    _label_axes(ax, plan, ox, oy, w, h, title, handles)
    fig.tight_layout()
    return fig


def write_plan_png(plan: Plan, path: str | Path, site: SiteGrid | None = None, obstacles: BaseGeometry | None = None, title: str | None = None) -> Path:
    path = Path(path)
    fig = render_plan(plan, site, obstacles, title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path
