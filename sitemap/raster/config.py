"""RasterConfig: every knob of ``sitemap rasterize`` with its default.

Lengths are metres on the ground; for a grid CRS in feet they are converted to the
CRS unit once (:meth:`RasterConfig.in_units`), so ``--resolution 0.1`` means 10 cm
whatever the CRS. The YAML section is ``rasterize:`` of ``--config``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field, field_validator


class TopSurfaceConfig(BaseModel):
    """The ``elevation`` band: the highest surface in a cell that is not a stray point.

    Points of a cell, sorted by height, split into vertical clusters wherever two
    consecutive points are more than ``gap`` apart. Clusters with fewer than
    ``min_cluster_points`` points are strays (dust, birds, multipath) and dropped. The
    top surface is the median of the highest remaining cluster when that cluster is a
    surface (its points span at most ``surface_extent``): the median of a plane sampled
    over a square cell is the plane's height at the centre, so it is unbiased on flat
    and sloped ground (a 40 deg pit wall spans ~12 cm in a 10 cm cell). A taller
    cluster is a vertical face (a wall, a pole seen from the side, a roof edge); its
    top is the median of its points within ``band`` of its highest point, so an
    obstacle's top is not averaged with its shaft.
    """

    gap: float = Field(0.25, gt=0)  # m
    min_cluster_points: int = Field(2, ge=1)
    band: float = Field(0.05, ge=0)  # m, ~3 sigma of RTK-LiDAR noise
    surface_extent: float = Field(0.3, ge=0)  # m: a 45 deg slope across a 10 cm cell + 6 sigma of noise


class GroundConfig(BaseModel):
    """The ``ground`` band: progressive morphological filter (Zhang et al. 2003) on the grid.

    Chosen over a cloth simulation because it is local (each output cell depends on a
    bounded neighbourhood, so tiles with a halo give the same answer as the whole
    grid and the work parallelises), has few, physical parameters, and keeps pits and
    cut faces (an opening never raises a depression).

    Windows grow exponentially (3, 5, 9, 17 cells...) up to ``fine_window`` at the grid
    resolution, then linearly by ``window_step`` up to ``max_window`` on a coarser grid
    (``coarse_cell``, the block maximum of the fine cells), Zhang's two growth laws.
    ``max_window`` must exceed the smaller side of the largest object to remove
    (buildings, containers, machines). A pass flags the cells that the wider opening
    lowers by more than ``dh0 + slope * (w_k - w_{k-1})`` (capped at ``dh_max``): terrain
    no steeper than ``slope`` never drops that much between two windows, a box-shaped
    object drops by its height. The linear steps keep that threshold small (0.71 m
    for 0.8 m steps), so a wide low object (a machine's undercarriage) is found as
    well as a tall one. The ground under objects is interpolated from the ground round
    them.
    """

    max_window: float = Field(20.0, gt=0)  # m: buildings up to 20 m deep
    fine_window: float = Field(2.0, gt=0)  # m: exponential windows at full resolution up to this
    window_step: float = Field(0.8, gt=0)  # m: linear growth beyond it
    coarse_cell: float = Field(0.4, gt=0)  # m: cell of the large-window passes (rounded to a power-of-two block)
    slope: float = Field(0.7, ge=0)  # tan of the steepest terrain the filter keeps (35 deg: spoil piles)
    dh0: float = Field(0.15, ge=0)  # m, initial height threshold (> sensor noise)
    dh_max: float = Field(2.5, gt=0)  # m
    spike_depth: float = Field(1.0, gt=0)  # m: a cell this far below all its neighbours is below-ground noise


class FillConfig(BaseModel):
    """Hole filling: only small occlusions (a gap at most ``max_hole`` across) in a
    continuous surface (the cells round the hole on one plane within ``max_rim_residual``)."""

    max_hole: float = Field(0.5, ge=0)  # m, bounding-box extent along both axes
    max_rim_residual: float = Field(0.1, gt=0)  # m: noise and curvature pass, a step (wall foot, rail) does not
    smoothing_iterations: int = Field(0, ge=0)


class RasterConfig(BaseModel):
    # m on the ground; "auto": from the header's point count and extent, about
    # auto_points_per_cell points a cell, rounded to 1, 2, 2.5 or 5 x 10^k m
    resolution: Annotated[float, Field(gt=0)] | Literal["auto"] = 0.1
    # Grid CRS, projected in metres: None / "auto" = the cloud's own CRS if projected in
    # metres, else the UTM zone of its centre; "utm" = that UTM zone; or an EPSG code / WKT
    # (for a file without a CRS record: the file's CRS, the grid following the rule above).
    crs: str | None = None
    # The heights' vertical CRS when the file does not say (or says wrong): an EPSG code /
    # WKT of a vertical CRS (EPSG:5773 EGM96 height; feet allowed), or "ellipsoidal".
    vertical_crs: str | None = None
    # Stop before allocating when the grid the header implies is larger than this or
    # sparser than min_points_per_cell (a wrong resolution or CRS, or a garbage header).
    max_cells: int = Field(300_000_000, ge=1)
    min_points_per_cell: float = Field(0.05, ge=0)
    auto_points_per_cell: float = Field(3.0, gt=0)
    tile_cells: int = Field(512, ge=16, le=2896)  # processing tile edge (cells); the halo spans as many tiles as it needs
    chunk_points: int = Field(250_000, ge=1)  # points decoded at a time (2 MB arrays: 8-20 % less CPU than 1 M, bench/rasterize.md)
    # Most points of one tile held at once in pass 2 (8 bytes each, as much again to sort:
    # 128 MB a task at the default);
    # a denser tile is reduced in bands of whole rows through scratch files.
    tile_points: int = Field(8_000_000, ge=1)
    # ECEF -> grid CRS: pyproj on a lattice of control points, interpolated and checked
    # to this bound per 16 m cube (exact where exceeded; GDAL's approximate transformer,
    # gdalwarp -et); 0 = exact pyproj transform of every point. 0.1 mm, 1/10 of the LAS scale.
    transform_tolerance: float = Field(1e-4, ge=0)  # m
    top: TopSurfaceConfig = Field(default_factory=TopSurfaceConfig)
    ground: GroundConfig = Field(default_factory=GroundConfig)
    fill: FillConfig = Field(default_factory=FillConfig)

    @field_validator("resolution")
    @classmethod
    def _finite(cls, v: float | str) -> float | str:
        if isinstance(v, float) and (v != v or v == float("inf")):
            raise ValueError("must be finite")
        return v
