"""What the simulated site holds: the configuration of :func:`sitemap.synth.world.build_world` (ENU metres)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel
from shapely.geometry import Polygon, box


class Rect(BaseModel):
    """An axis-aligned rectangle in ENU metres."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    def polygon(self) -> Polygon:
        return box(self.xmin, self.ymin, self.xmax, self.ymax)


class PileConfig(BaseModel):
    """A soil pile: an elliptic cosine bump (slopes ~30 deg, near the angle of repose)."""

    x: float
    y: float
    a: float  # semi-axis along the rotated x (m)
    b: float  # semi-axis along the rotated y (m)
    height: float
    yaw_deg: float = 0.0


class BlockConfig(BaseModel):
    """A box-shaped structure standing on the ground: a building, a site container, a machine part."""

    kind: Literal["building", "container", "machine"]
    x: float
    y: float
    length: float  # along the yaw direction (m)
    width: float
    height: float  # above the lowest ground under it (m)
    yaw_deg: float = 0.0
    z_base: float = 0.0  # bottom above the ground (stacked containers, a machine's cab)


# The neighbourhood and the site equipment: buildings round the site (it is in a town),
# office containers, a parked excavator. Besides realism they give LiDAR odometry the
# vertical structure a bare field lacks.
DEFAULT_BLOCKS: tuple[BlockConfig, ...] = (
    BlockConfig(kind="building", x=-16.0, y=41.0, length=30.0, width=12.0, height=15.0),
    BlockConfig(kind="building", x=22.0, y=39.0, length=26.0, width=10.0, height=12.0, yaw_deg=4.0),
    BlockConfig(kind="building", x=-50.0, y=-2.0, length=42.0, width=10.0, height=9.0, yaw_deg=90.0),
    BlockConfig(kind="building", x=53.0, y=-4.0, length=34.0, width=12.0, height=18.0, yaw_deg=88.0),
    BlockConfig(kind="building", x=-20.0, y=-43.0, length=30.0, width=10.0, height=10.0, yaw_deg=-3.0),
    BlockConfig(kind="building", x=24.0, y=-44.0, length=24.0, width=12.0, height=21.0),
    BlockConfig(kind="container", x=14.0, y=5.0, length=6.06, width=2.44, height=2.6),
    BlockConfig(kind="container", x=21.0, y=5.0, length=6.06, width=2.44, height=2.6),
    BlockConfig(kind="container", x=21.0, y=5.0, length=6.06, width=2.44, height=2.6, z_base=2.6),
    BlockConfig(kind="machine", x=-9.0, y=9.5, length=4.2, width=2.6, height=1.1, yaw_deg=20.0),
    BlockConfig(kind="machine", x=-9.2, y=9.4, length=2.8, width=2.4, height=2.0, yaw_deg=20.0, z_base=1.1),
)


class WorldConfig(BaseModel):
    """The site layout. Defaults are the shipped sample site."""

    seed: int = 0
    # Origin of the ENU frame: a site in Zurich-Oerlikon, ellipsoidal height.
    origin_lat: float = 47.408
    origin_lon: float = 8.507
    origin_h: float = 540.0
    bounds: tuple[float, float, float, float] = (-40.0, -30.0, 40.0, 30.0)
    # Terrain mesh: fine grid inside the bounds, coarse apron outside so far beams land.
    resolution_m: float = 0.2
    apron_m: float = 40.0
    apron_resolution_m: float = 1.0
    slope: tuple[float, float] = (0.012, -0.006)  # dz/dx, dz/dy: gentle drainage slope
    noise_amplitude_m: float = 0.25  # RMS of the smooth terrain undulation
    noise_wavelength_m: tuple[float, float] = (18.0, 60.0)
    roughness_m: float = 0.02  # RMS of short-wavelength bumps (3-6 m)
    noise_modes: int = 24
    # Flat open area (noise faded out) holding the design dig and dump areas.
    flat_area: Rect = Rect(xmin=-6.0, ymin=-26.0, xmax=31.0, ymax=-6.0)
    flat_blend_m: float = 6.0
    # Already dug pit: floor rectangle, depth below the rim and wall slope.
    pit_floor: Rect = Rect(xmin=-28.5, ymin=-17.0, xmax=-21.5, ymax=-11.0)
    pit_depth: float = 2.5
    pit_slope_deg: float = 40.0
    piles: list[PileConfig] = [
        PileConfig(x=22.0, y=14.0, a=6.0, b=4.5, height=2.5, yaw_deg=15.0),
        PileConfig(x=6.0, y=15.0, a=5.0, b=3.5, height=2.0, yaw_deg=-30.0),
        PileConfig(x=-6.0, y=16.0, a=3.0, b=3.0, height=1.5),
    ]
    # Site fence south of the dig area: posts every post_spacing_m plus two thin rails.
    fence: tuple[tuple[float, float], tuple[float, float]] = ((-4.0, -24.0), (16.0, -24.0))
    fence_height: float = 1.8
    fence_post_spacing_m: float = 2.5
    fence_post_radius: float = 0.05
    fence_rail_size: float = 0.03
    fence_rail_heights: tuple[float, ...] = (1.0, 1.77)
    # Wall between the two legs of the survey loop.
    wall_center: tuple[float, float] = (-20.0, 12.0)
    wall_length: float = 10.0
    wall_thickness: float = 0.3
    wall_height: float = 2.5
    wall_yaw_deg: float = 0.0
    poles: list[tuple[float, float]] = [(-36.0, 26.0), (36.0, -27.0), (0.0, 27.0), (-12.0, -2.0)]
    pole_radius: float = 0.1
    pole_height: float = 5.0
    blocks: list[BlockConfig] = list(DEFAULT_BLOCKS)
    # Design areas (the sample design.kml): dig 15.6 x 11.5 m (the paper's pit), dump east of it.
    design_dig: Rect = Rect(xmin=-2.0, ymin=-21.5, xmax=13.6, ymax=-10.0)
    design_dig_depth: float = 1.0
    # Dump placed as a survey engineer would, from the default machine profile: the lane's last
    # stand digs the pit's east end with its front zone (r_min 4.5 m), so it stands at x >= 18.1
    # and its footprint with margin (5.0 / 2 + 0.3 m) ends at 20.9; xmin 21.5 leaves it 0.6 m of
    # standing room, and its back dump zones (3.5-7.5 m) still reach x 21.5-25. Room:
    # 9.5 x 17 m x 1.5 m pile height = 242 m3 against the 179 m3 cut (+35 %). Flat ground
    # (flat_area) ends at x 31; the fence (y -24, x <= 16) stays west of it.
    design_dump: Rect = Rect(xmin=21.5, ymin=-24.0, xmax=31.0, ymax=-7.0)
    design_neutral: Rect = Rect(xmin=-13.0, ymin=-22.0, xmax=-6.5, ymax=-13.0)
    design_nogo_margin_m: float = 1.0  # no-go = existing pit rim + margin
    survey_mark: tuple[float, float] = (-8.0, -6.0)
