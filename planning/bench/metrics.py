"""Benchmark metrics of a base-pose sequence on a site (paper §V-A, eqs. 10-11).

With ``A_d`` the dig area, ``N_w`` the number of base poses (workspaces), ``L_p`` the
length of the path through them and ``R_max`` the largest reach of any zone:

* path score ``S_p = L_p / sqrt(A_d)`` (eq. 10; digbench ``path_score``);
* workspace score ``S_w = N_w * A_w / A_d`` with ``A_w = 1/2 * pi * R_max^2`` (eq. 11);
  ``S_w_digbench`` uses ``A_w = pi^2 / 2 * R_max^2``, the constant of digbench's
  ``compute_scores`` (the form the paper's tables are comparable with);
* coverage: the fraction of dig cells within ``R_max`` of some base pose (the
  paper's and digbench's definition);
* strict coverage: the fraction of dig cells inside a dig zone (front or front
  side) of some base pose - what the machine can actually reach with the bucket.

A sequence succeeds when it has poses and every pose's footprint is collision-free,
on the map and never on dug ground. Which pose digs a cell is the local planner's
choice, so "dug" is judged without knowing it: a pose stands on dug ground when its
footprint covers a dig cell that no pose after it can reach with a dig zone - that
cell must have been dug already. The condition is exact: when no pose fails it,
assigning every cell to the last pose that reaches it is a digging order in which no
pose ever stands on dug ground (a pose cannot dig under itself: the dig zones start
beyond the footprint). Footprints are the chassis rectangle without the safety
margin, shrunk by ``dug_tolerance_m`` so that touching a boundary within one grid
cell does not count. Cells are the centres of a grid of ``resolution_m``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import shapely
from affine import Affine
from pydantic import BaseModel, Field
from shapely.geometry.base import BaseGeometry

from planning.bench.datasets import BenchSite
from planning.geometry.footprint import FootprintBox
from sitemap.machine import MachineProfile


class MetricsConfig(BaseModel):
    resolution_m: float = Field(0.2, gt=0, description="grid of dig cells (digbench maps use 0.05-1 m)")
    max_cells: int = Field(4_000_000, gt=0, description="coarsen the grid for very large sites to stay under this")
    dug_tolerance_m: float = Field(0.2, ge=0, description="footprints shrink by this before the collision/dug/map tests")


# -- scores ----------------------------------------------------------------------------------


def path_length(xy: np.ndarray) -> float:
    """Length of the polyline through the poses in order (m)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0


def path_score(length_m: float, dig_area_m2: float) -> float:
    """S_p = L_p / sqrt(A_d) (eq. 10)."""
    return length_m / math.sqrt(dig_area_m2) if dig_area_m2 > 0 else math.nan


def workspace_score(n_poses: int, dig_area_m2: float, r_max: float) -> float:
    """S_w = N_w * (pi R_max^2 / 2) / A_d (eq. 11)."""
    return n_poses * 0.5 * math.pi * r_max**2 / dig_area_m2 if dig_area_m2 > 0 else math.nan


def workspace_score_digbench(n_poses: int, dig_area_m2: float, r_max: float) -> float:
    """S_w with digbench's constant: N_w * (pi^2 / 2) R_max^2 / A_d."""
    return n_poses * 0.5 * math.pi**2 * r_max**2 / dig_area_m2 if dig_area_m2 > 0 else math.nan


# -- the dig raster --------------------------------------------------------------------------


@dataclass
class DigRaster:
    """Dig cells on a north-up grid: ``mask[row, col]``; cell centres via ``transform``."""

    mask: np.ndarray
    transform: Affine

    @classmethod
    def of(cls, dig: BaseGeometry, margin: float, resolution: float, max_cells: int) -> DigRaster:
        from rasterio.features import rasterize

        x0, y0, x1, y1 = dig.bounds
        x0, y0, x1, y1 = x0 - margin, y0 - margin, x1 + margin, y1 + margin
        res = max(resolution, math.sqrt((x1 - x0) * (y1 - y0) / max_cells))
        cols = max(1, math.ceil((x1 - x0) / res))
        rows = max(1, math.ceil((y1 - y0) / res))
        t = Affine(res, 0.0, x0, 0.0, -res, y1)
        mask = rasterize([(dig, 1)], out_shape=(rows, cols), transform=t, fill=0, dtype="uint8", all_touched=False).astype(bool)
        return cls(mask, t)

    @property
    def resolution(self) -> float:
        return float(self.transform.a)

    def centres(self, rows: slice, cols: slice) -> tuple[np.ndarray, np.ndarray]:
        c = np.arange(cols.start, cols.stop) + 0.5
        r = np.arange(rows.start, rows.stop) + 0.5
        return np.meshgrid(self.transform.c + c * self.transform.a, self.transform.f + r * self.transform.e)

    def window(self, x: float, y: float, radius: float) -> tuple[slice, slice]:
        """Rows/cols of the cells whose centres may lie within ``radius`` of (x, y)."""
        t = self.transform
        rows, cols = self.mask.shape
        c0 = max(0, int(math.floor((x - radius - t.c) / t.a)))
        c1 = min(cols, int(math.ceil((x + radius - t.c) / t.a)) + 1)
        r0 = max(0, int(math.floor((y + radius - t.f) / t.e)))
        r1 = min(rows, int(math.ceil((y - radius - t.f) / t.e)) + 1)
        return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))

    def dig_centres(self) -> np.ndarray:
        r, c = np.nonzero(self.mask)
        x = self.transform.c + (c + 0.5) * self.transform.a
        y = self.transform.f + (r + 0.5) * self.transform.e
        return np.column_stack([x, y])


# -- per-pose checks -------------------------------------------------------------------------


def footprints(machine: MachineProfile, poses: np.ndarray, shrink: float = 0.0) -> np.ndarray:
    """Chassis rectangles (no safety margin) of ``poses`` (N x 3: x, y, yaw), shrunk by ``shrink``."""
    return FootprintBox.of(machine, margin=False, grow=-shrink, floor=1e-3).polygons(poses)


def in_footprint(machine: MachineProfile, x: float, y: float, yaw: float, px: np.ndarray, py: np.ndarray, shrink: float) -> np.ndarray:
    """Which points lie under the chassis (no safety margin) shrunk by ``shrink``."""
    return FootprintBox.of(machine, margin=False, grow=-shrink).contains(x, y, yaw, px, py)


@dataclass
class SiteMetrics:
    n_poses: int
    dig_area_m2: float
    path_length_m: float
    S_p: float
    S_w: float
    S_w_digbench: float
    coverage: float
    coverage_strict: float
    n_collisions: int
    n_off_map: int
    n_on_dug: int
    success: bool
    reasons: list[str] = field(default_factory=list)
    first_on_dug: int | None = None  # index of the first pose standing on dug ground

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _paper_coverage(raster: DigRaster, poses: np.ndarray, r_max: float) -> float:
    """Paper coverage: dig cells within R_max of some pose (a KD-tree over the poses)."""
    if not (len(poses) and raster.mask.any()):
        return 0.0
    from scipy.spatial import cKDTree

    d, _ = cKDTree(poses[:, :2]).query(raster.dig_centres(), distance_upper_bound=r_max)
    return float(np.isfinite(d).mean())


def _last_reaching(raster: DigRaster, poses: np.ndarray, machine: MachineProfile) -> np.ndarray:
    """last[r, c]: the last pose whose dig zones reach dig cell (r, c); -1 if none does."""
    from planning.workspace import points_in_dig_zones

    last = np.full(raster.mask.shape, -1, dtype=np.int64)
    reach = max((z.r_max for z in machine.zones if z.dig), default=machine.r_max)
    for i, (x, y, yaw) in enumerate(poses):
        rs, cs = raster.window(x, y, reach)
        sub = raster.mask[rs, cs]
        if sub.any():
            px, py = raster.centres(rs, cs)
            hit = sub & points_in_dig_zones(machine, x, y, yaw, px, py)
            last[rs, cs][hit] = i
    return last


def _on_dug(raster: DigRaster, last: np.ndarray, poses: np.ndarray, machine: MachineProfile, tol: float) -> np.ndarray:
    """A pose on a dig cell that only earlier poses reach stands on dug ground."""
    half_diag = math.hypot(machine.footprint.length, machine.footprint.width) / 2
    on_dug = np.zeros(len(poses), dtype=bool)
    for i, (x, y, yaw) in enumerate(poses):
        rs, cs = raster.window(x, y, half_diag)
        sub = last[rs, cs]
        done = (sub >= 0) & (sub < i)
        if done.any():
            px, py = raster.centres(rs, cs)
            on_dug[i] = bool((done & in_footprint(machine, x, y, yaw, px, py, tol)).any())
    return on_dug


def _footprint_checks(site: BenchSite, poses: np.ndarray, machine: MachineProfile, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pose: (footprint collides with an obstacle, footprint leaves the map)."""
    n = len(poses)
    fps = footprints(machine, poses, tol) if n else np.empty(0, dtype=object)
    collides = np.zeros(n, dtype=bool)
    off_map = np.zeros(n, dtype=bool)
    if n and site.obstacles is not None and not site.obstacles.is_empty:
        obst = site.obstacles
        shapely.prepare(obst)
        collides = np.asarray(shapely.intersects(obst, fps), dtype=bool)
    if n and site.map_extent is not None:
        ext = site.map_extent
        shapely.prepare(ext)
        off_map = ~np.asarray(shapely.contains(ext, fps), dtype=bool)
    return collides, off_map


def _failure_reasons(n: int, collides: np.ndarray, off_map: np.ndarray, on_dug: np.ndarray) -> list[str]:
    reasons: list[str] = []
    if n == 0:
        reasons.append("no base poses")
    if collides.any():
        reasons.append(f"{int(collides.sum())} pose(s) collide with obstacles (first: {int(np.argmax(collides))})")
    if off_map.any():
        reasons.append(f"{int(off_map.sum())} pose(s) off the map (first: {int(np.argmax(off_map))})")
    if on_dug.any():
        reasons.append(f"{int(on_dug.sum())} pose(s) stand on dug ground (first: {int(np.argmax(on_dug))})")
    return reasons


def evaluate(site: BenchSite, poses: np.ndarray, machine: MachineProfile, cfg: MetricsConfig | None = None) -> SiteMetrics:
    """All metrics of a pose sequence (N x 3: x, y, yaw in the site CRS, execution order)."""
    cfg = cfg or MetricsConfig()
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    n = len(poses)
    area = site.dig_area_m2
    r_max = machine.r_max
    length = path_length(poses[:, :2])
    raster = DigRaster.of(site.dig, 1.0, cfg.resolution_m, cfg.max_cells)
    n_dig = int(raster.mask.sum())
    coverage = _paper_coverage(raster, poses, r_max)
    last = _last_reaching(raster, poses, machine)
    coverage_strict = float((last[raster.mask] >= 0).sum() / n_dig) if n_dig else 0.0
    on_dug = _on_dug(raster, last, poses, machine, cfg.dug_tolerance_m)
    collides, off_map = _footprint_checks(site, poses, machine, cfg.dug_tolerance_m)
    reasons = _failure_reasons(n, collides, off_map, on_dug)
    return SiteMetrics(
        n_poses=n,
        dig_area_m2=area,
        path_length_m=length,
        S_p=path_score(length, area),
        S_w=workspace_score(n, area, r_max),
        S_w_digbench=workspace_score_digbench(n, area, r_max),
        coverage=coverage,
        coverage_strict=coverage_strict,
        n_collisions=int(collides.sum()),
        n_off_map=int(off_map.sum()),
        n_on_dug=int(on_dug.sum()),
        success=not reasons,
        reasons=reasons,
        first_on_dug=int(np.argmax(on_dug)) if on_dug.any() else None,
    )


def coverage_ceiling(
    site: BenchSite, machine: MachineProfile, resolution: float = 0.1, headings: int = 16, margin: bool = True, max_cells: int = 16_000_000
) -> float:
    """The most the paper's coverage can be on ``site``: the fraction of dig cells within
    ``R_max`` of some stand whose footprint (with the safety margin if ``margin``) lies
    on the map, clear of obstacles, at one of ``headings`` headings. Ground no such stand
    is that near - a passage between buildings narrower than the machine - no planner
    can cover; a plan's coverage is read against this.

    Free stands are found on a raster: the blocked ground (obstacles, beyond the map)
    dilated by the footprint at each heading (an FFT convolution); the distance from
    each dig cell to the nearest free stand is a Euclidean distance transform. The
    raster errs on the generous side (cells blocked by their centre, the footprint
    shrunk by half a cell), so the value is an upper bound up to the headings sampled.
    """
    from rasterio.features import rasterize
    from scipy import ndimage
    from scipy.signal import fftconvolve

    from planning.workspace import footprint_half_extents

    hl, hw = footprint_half_extents(machine, margin)
    r_max = machine.r_max
    dig = DigRaster.of(site.dig, 1.0, MetricsConfig().resolution_m, MetricsConfig().max_cells)
    centres = dig.dig_centres()
    if not len(centres):
        return 0.0
    pad = r_max + math.hypot(hl, hw) + 1.0
    region = site.map_extent if site.map_extent is not None else site.dig
    x0, y0, x1, y1 = region.bounds
    x0, y0, x1, y1 = x0 - pad, y0 - pad, x1 + pad, y1 + pad
    res = max(resolution, math.sqrt((x1 - x0) * (y1 - y0) / max_cells))
    cols, rows = math.ceil((x1 - x0) / res), math.ceil((y1 - y0) / res)
    t = Affine(res, 0.0, x0, 0.0, -res, y1)
    shapes = [(site.obstacles, 1)] if site.obstacles is not None and not site.obstacles.is_empty else []
    blocked = rasterize(shapes, out_shape=(rows, cols), transform=t, fill=0, dtype="uint8") if shapes else np.zeros((rows, cols), np.uint8)
    if site.map_extent is not None:  # beyond the map
        blocked |= rasterize([(site.map_extent, 1)], out_shape=(rows, cols), transform=t, fill=0, dtype="uint8") ^ 1
    blocked_f = blocked.astype(np.float32)
    # Footprint kernels: cell offsets whose centre lies in the rotated rectangle.
    k = int(math.ceil((math.hypot(hl, hw) + res) / res))
    ky, kx = np.mgrid[-k : k + 1, -k : k + 1] * res
    free = np.zeros((rows, cols), dtype=bool)
    inner = FootprintBox.of(machine, margin, grow=-res / 2)  # shrunk by half a cell: the generous side
    for yaw in np.arange(headings) * math.pi / headings:  # a rectangle: [0, π) covers every heading
        kernel = inner.contains(0.0, 0.0, float(yaw), kx, ky).astype(np.float32)
        hits = fftconvolve(blocked_f, kernel, mode="same")
        free |= hits < 0.5
    if not free.any():
        return 0.0
    dist = ndimage.distance_transform_edt(~free) * res  # to the nearest free stand centre
    cc = np.clip(((centres[:, 0] - t.c) / res).astype(int), 0, cols - 1)
    rr = np.clip(((centres[:, 1] - t.f) / t.e).astype(int), 0, rows - 1)
    return float((dist[rr, cc] <= r_max).mean())
