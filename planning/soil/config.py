"""SoilConfig: the parameters of the volumetric soil simulation (paper §III-C).

The scoop's own parameters (Table 1) live on the machine profile
(:class:`sitemap.machine.DiggingParams`); this model holds what belongs to the soil.
"""

from __future__ import annotations

from pydantic import BaseModel, Field


class SoilConfig(BaseModel):
    swell_factor: float = Field(1.0, gt=0)  # dumped volume = scooped volume x swell (paper: 1.0)
    dump_slices: int = Field(5, ge=1)  # eq. 5: N bucket slices, one Gaussian each
    dump_sigma_along: float = Field(0.5, gt=0)  # m, slice Gaussian std along the bucket heading
    dump_sigma_across: float = Field(0.3, gt=0)  # m, slice Gaussian std along the cutting edge
    dump_truncate_sigma: float = Field(4.0, gt=0)  # deposit evaluated within this many std
    relax: bool = True  # angle-of-repose relaxation of loose soil after every dump
    repose_angle_deg: float = Field(35.0, gt=0, lt=90)
    relax_tolerance: float = Field(1e-3, gt=0)  # m, stop when no step exceeds the repose slope by more
    relax_max_iter: int = Field(2000, ge=1)
