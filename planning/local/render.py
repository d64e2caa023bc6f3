"""plan/excavation.png and plan/excavation.gif: the paper's Fig. 11/12 views (matplotlib, Pillow).

The PNG shows the excavation mask with one pose's workspace zones over its dumping
cost (the signed distance to the permanent dump of eq. 6), beside the final cut and
fill. The GIF animates the elevation change pose by pose.
"""

from __future__ import annotations

import io

import numpy as np

from planning.local.mask import SiteInputs
from planning.workspace import footprint_polygon, workspace_polygons
from sitemap.machine import MachineProfile

MASK_COLOURS = ["#ffffff", "#c0504d", "#4f9d4f", "#a6a6a6", "#222222", "#e6a020", "#7f6fb0"]
MASK_NAMES = ["outside", "dig", "dump", "neutral", "no-go", "boundary", "no-dump"]


def _extent(site: SiteInputs, step: int = 1):
    x0, y1 = site.grid.transform.c, site.grid.transform.f
    rows, cols = site.grid.shape
    r = site.grid.resolution
    return [x0, x0 + cols * r, y1 - rows * r, y1]


def render_png(site: SiteInputs, elevation: np.ndarray, poses: np.ndarray, machine: MachineProfile, pose_index: int, title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, TwoSlopeNorm

    fig, axes = plt.subplots(1, 2, figsize=(13, 6), constrained_layout=True)
    ext = _extent(site)
    ax = axes[0]
    sdf = np.where(np.isfinite(site.sdf), site.sdf, np.nan)
    if np.isfinite(sdf).any():
        im = ax.imshow(sdf, extent=ext, cmap="Greens_r", alpha=0.6)
        fig.colorbar(im, ax=ax, shrink=0.7, label="dumping cost: distance to permanent dump (m)")
    m = np.ma.masked_equal(site.mask, 0)
    ax.imshow(m, extent=ext, cmap=ListedColormap(MASK_COLOURS), vmin=-0.5, vmax=6.5, alpha=0.55, interpolation="nearest")
    ax.plot(poses[:, 0], poses[:, 1], "-", color="#1f4e79", lw=0.8)
    ax.plot(poses[:, 0], poses[:, 1], "o", color="#1f4e79", ms=2.5)
    if len(poses):
        x, y, t = poses[pose_index]
        colours = {"front": "#c0504d", "front_left": "#f08080", "front_right": "#f08080", "back_left": "#4f9d4f", "back_right": "#4f9d4f"}
        for name, poly in workspace_polygons(machine, x, y, t).items():
            xs, ys = poly.exterior.xy
            ax.fill(xs, ys, alpha=0.25, color=colours.get(name, "#888888"))
            ax.plot(xs, ys, lw=0.8, color=colours.get(name, "#888888"))
        fx, fy = footprint_polygon(machine, x, y, t).exterior.xy
        ax.plot(fx, fy, color="k", lw=1.0)
    ax.set_title(f"mask, zones of base pose {pose_index}, dumping cost")
    ax.set_aspect("equal")
    ax = axes[1]
    with np.errstate(invalid="ignore"):
        d = elevation - site.elevation0
    lim = max(float(np.nanmax(np.abs(d))) if np.isfinite(d).any() else 0.0, 0.05)
    im = ax.imshow(d, extent=ext, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -lim, lim))
    fig.colorbar(im, ax=ax, shrink=0.7, label="final - original (m): blue cut, red fill")
    ax.plot(poses[:, 0], poses[:, 1], "o", color="k", ms=2)
    ax.set_title("simulated surface after the last pose")
    ax.set_aspect("equal")
    fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def render_gif(site: SiteInputs, frames: list[np.ndarray], poses: np.ndarray, step: int, duration_ms: int = 400) -> bytes:
    """One frame per pose: elevation change (decimated by ``step``) with the stand marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm
    from PIL import Image

    h0 = site.elevation0[::step, ::step]
    lim = 0.05
    for f in frames:
        with np.errstate(invalid="ignore"):
            lim = max(lim, float(np.nanmax(np.abs(f - h0))) if np.isfinite(f - h0).any() else 0.0)
    ext = _extent(site)
    images = []
    for i, f in enumerate(frames):
        fig, ax = plt.subplots(figsize=(6, 5), constrained_layout=True)
        ax.imshow(f - h0, extent=ext, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -lim, lim))
        if i < len(poses):
            ax.plot(poses[i, 0], poses[i, 1], "ko", ms=5)
        ax.set_title(f"after base pose {i}")
        ax.set_aspect("equal")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=70)
        plt.close(fig)
        images.append(Image.open(io.BytesIO(buf.getvalue())).convert("P", palette=Image.Palette.ADAPTIVE))
    out = io.BytesIO()
    if not images:
        images = [Image.new("P", (10, 10))]
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:], duration=duration_ms, loop=0)
    return out.getvalue()
