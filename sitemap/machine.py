"""MachineProfile: the excavator the plans are made for.

Defaults describe a 12 t walking excavator like the paper's Menzi Muck M545
(Terenzi & Hutter 2024, Fig. 5 and §V). Every stage that needs geometry or limits
(traversability in ``rasterize``, workspaces in ``plan``) reads it from here, never
from literals, and a YAML file overrides it (``--machine FILE.yaml``).

Angles are radians unless the name says ``_deg``. Zone angles are measured from the
machine's forward axis (x forward, y left), counter-clockwise positive.
"""

from __future__ import annotations

import math
from pathlib import Path

from pydantic import BaseModel, Field, model_validator

from sitemap.config import load_model


class Zone(BaseModel):
    """An annular sector of the local workspace around the base pose (cabin pivot)."""

    name: str
    angle_min: float  # rad, from the forward axis, CCW positive
    angle_max: float
    r_min: float  # m
    r_max: float
    dig: bool = False
    dump: bool = False

    @model_validator(mode="after")
    def _check(self) -> Zone:
        if not (self.r_max > self.r_min >= 0):
            raise ValueError(f"zone {self.name}: need r_max > r_min >= 0")
        if not self.angle_max > self.angle_min:
            raise ValueError(f"zone {self.name}: need angle_max > angle_min")
        return self


def _default_zones() -> list[Zone]:
    # Paper Fig. 5: front dig zone of 1.9 rad, 4.5-7.0 m; front sides dig or dump,
    # 3.5-7.5 m; back sides dump only. Side and back sectors split the rest of the circle.
    half = 1.9 / 2
    side = math.radians(55.0)  # front-left/right sector width beyond the front zone
    return [
        Zone(name="front", angle_min=-half, angle_max=half, r_min=4.5, r_max=7.0, dig=True),
        Zone(name="front_left", angle_min=half, angle_max=half + side, r_min=3.5, r_max=7.5, dig=True, dump=True),
        Zone(name="front_right", angle_min=-half - side, angle_max=-half, r_min=3.5, r_max=7.5, dig=True, dump=True),
        Zone(name="back_left", angle_min=half + side, angle_max=math.pi - 0.35, r_min=3.5, r_max=7.5, dump=True),
        Zone(name="back_right", angle_min=-math.pi + 0.35, angle_max=-half - side, r_min=3.5, r_max=7.5, dump=True),
    ]


class Footprint(BaseModel):
    """The chassis rectangle the machine occupies on the ground, centred on the base pose."""

    length: float = 5.0  # m, along the forward axis
    width: float = 3.0  # m (legs spread)
    margin: float = 0.3  # m safety margin added on every side for collision checks


class TraversabilityLimits(BaseModel):
    """What the machine can drive over (used to build the ``traversable`` band)."""

    max_slope_deg: float = 20.0
    max_step: float = 0.35  # m, height jump within the step window
    step_window: float = 0.6  # m, scale over which steps are measured (wheel/leg contact)
    max_roughness: float = 0.12  # m, residual std of a local plane fit
    roughness_window: float = 0.5  # m
    max_object_height: float = 0.35  # m above ground that the chassis clears


class DiggingParams(BaseModel):
    """The parametrised scoop of the digging planner (paper §III-F, Table 1).

    Fields without a paper symbol in the comment are this project's choices.
    """

    h_max: float = Field(0.3, gt=0)  # m, Table 1 h_max: deepest penetration under the surface
    gamma_min: float = Field(0.5, gt=0, lt=math.pi / 2)  # rad, Table 1 attitude at penetration
    gamma_max: float = Field(1.5, gt=0)  # rad, Table 1 attitude at the end of the drag
    gamma_max_dirt: float = Field(0.9, gt=0)  # rad, Table 1 attitude at the end of the drag in loose soil
    v_max: float = Field(0.8, gt=0)  # m3, Table 1 V_max: the drag stops when this much is scooped
    v_bucket: float = Field(0.6, gt=0)  # m3, Table 1 V_b: nominal bucket volume (fill ratio)
    h_closing: float = Field(0.5, ge=0)  # m, Table 1 h_c: vertical lift while the bucket closes
    velocity: float = Field(0.5, gt=0)  # m/s, Table 1 bucket speed for the scoop's time estimate
    bucket_width: float = Field(1.0, gt=0)  # m, cutting edge width
    r_self_collision: float = Field(3.0, ge=0)  # m, the drag stops this close to the cabin pivot
    air_velocity: float = Field(1.0, gt=0)  # m/s, bucket speed of the in-air dump/approach motions
    air_clearance: float = Field(0.3, ge=0)  # m, in-air motions keep this far above the ground
    grading_expansion: float = Field(0.1, ge=0)  # front zone grown by this fraction for grading sweeps
    n_init: int = Field(20, ge=2)  # eq. 7 sampler: quasi-uniform starting points
    n_iter: int = Field(10, ge=0)  # eq. 7: expected-improvement refinements
    init_noise: float = Field(0.25, ge=0)  # sampler jitter, in units of the point spacing


class MachineProfile(BaseModel):
    name: str = "12 t walking excavator (Menzi Muck M545-like)"
    footprint: Footprint = Field(default_factory=Footprint)
    zones: list[Zone] = Field(default_factory=_default_zones)
    traversability: TraversabilityLimits = Field(default_factory=TraversabilityLimits)
    bucket_volume_m3: float = 0.5
    max_dig_depth_m: float = 4.0
    turning_radius_m: float = 4.0  # for Reeds-Shepp navigation
    speed_m_s: float = 0.8
    turn_cost_m: float = 5.0  # equivalent path length charged per lane turn (corner DP)
    digging: DiggingParams = Field(default_factory=DiggingParams)  # Table 1 scoop parameters

    @property
    def r_max(self) -> float:
        """Largest reach of any zone (R_max in the paper's metrics)."""
        return max(z.r_max for z in self.zones)

    def zone(self, name: str) -> Zone:
        for z in self.zones:
            if z.name == name:
                return z
        raise KeyError(name)

    @classmethod
    def load(cls, path: str | Path | None = None) -> MachineProfile:
        return load_model(cls, path)
