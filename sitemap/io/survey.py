"""The survey base class and its settings: what every survey reader implements.

``sitemap.io.open_survey(path)`` (the factory, in the package) returns a
:class:`Survey` that lists its sweeps cheaply, holds all GPS fixes, and streams
sweeps one at a time in time order (it can be iterated again: registration reads
twice). The formats are described in ``docs/survey_input.md``. The readers'
shared helpers live in :mod:`sitemap.io.sweeps`, so readers import this module
and that one, and nothing here imports a reader.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from sitemap.errors import SitemapError
from sitemap.types import GpsFixes, Sweep


class SurveyConfig(BaseModel):
    """Per-survey settings (``survey.yaml``)."""

    model_config = ConfigDict(extra="forbid")

    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """GPS antenna position in the LiDAR frame (m)."""
    time_offset_s: float = 0.0
    """LiDAR clock minus GPS clock: ``t_lidar = t_gps + time_offset_s``."""
    min_range_m: float = Field(1.0, ge=0.0)
    max_range_m: float = Field(120.0, gt=0.0)

    @field_validator("lever_arm", "time_offset_s")
    @classmethod
    def _finite(cls, v):  # noqa: ANN001, ANN206 - pydantic hook
        if not np.all(np.isfinite(np.asarray(v, dtype=np.float64))):
            raise ValueError("must be finite")
        return v

    @model_validator(mode="after")
    def _ranges(self) -> SurveyConfig:
        if self.max_range_m <= self.min_range_m:
            raise ValueError("max_range_m must be greater than min_range_m")
        return self


class Survey(abc.ABC):
    """A survey: sweeps (LiDAR clock, sensor frame) plus GPS fixes (GPS clock)."""

    source: Path
    config: SurveyConfig
    gps: GpsFixes
    skipped: list[tuple[str, str]]

    @abc.abstractmethod
    def __len__(self) -> int:
        """Number of sweeps (cheap: a listing or a message count)."""

    @abc.abstractmethod
    def times(self) -> np.ndarray:
        """Sweep times (LiDAR clock), strictly increasing."""

    @abc.abstractmethod
    def _read(self, indices: range) -> Iterator[Sweep]:
        """Yield the sweeps at ``indices`` (increasing), skipping unreadable ones."""

    def sweeps(self, start: int = 0, stop: int | None = None, step: int = 1) -> Iterator[Sweep]:
        """Stream sweeps ``[start:stop:step]`` in time order, one in memory at a time.

        A corrupt or empty sweep is not yielded; it is appended to ``skipped``
        as ``(source, reason)`` (once per survey, however often it is read).
        """
        if step < 1:
            raise ValueError("step must be >= 1")
        return self._read(range(len(self))[start:stop:step])

    def _skip(self, source: str, reason: str) -> None:
        entry = (source, " ".join(reason.split()))
        if entry not in self.skipped:
            self.skipped.append(entry)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.source)!r}, sweeps={len(self)}, fixes={len(self.gps)})"


def load_survey_config(path: Path) -> SurveyConfig:
    """``survey.yaml`` as a SurveyConfig (defaults where absent); SitemapError naming it if invalid."""
    from sitemap.config import load_model

    if not path.is_file():
        return SurveyConfig()
    return load_model(SurveyConfig, path)


def check_time_overlap(survey: Survey) -> None:
    """SitemapError naming the GPS source unless GPS (+ offset) and sweep times overlap."""
    gps = survey.gps
    where = gps.source or survey.source
    valid = gps.valid()
    if not np.any(valid):
        raise SitemapError("no GPS fix with a position (all rows are outages)", where)
    t_gps = gps.time[valid] + survey.config.time_offset_s
    t_sweep = survey.times()
    if len(t_sweep) == 0:
        raise SitemapError("no sweeps", survey.source)
    lo, hi = max(t_gps[0], t_sweep[0]), min(t_gps[-1], t_sweep[-1])
    if lo > hi:
        raise SitemapError(
            f"GPS times {t_gps[0]:.3f}..{t_gps[-1]:.3f} (with time_offset_s {survey.config.time_offset_s:g}) "
            f"do not overlap sweep times {t_sweep[0]:.3f}..{t_sweep[-1]:.3f}",
            where,
        )
