"""Readers and writers: one module a format.

:func:`open_survey` is the one entry to survey input (a survey directory or a
ROS 1 / ROS 2 bag). It lives here, above the readers, so the readers import only
the base class (:mod:`sitemap.io.survey`) and the shared helpers
(:mod:`sitemap.io.sweeps`) and the modules form no import cycle. The readers are
imported when a survey is opened (rosbags is slow to import).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from sitemap.errors import SitemapError

if TYPE_CHECKING:
    from sitemap.io.survey import Survey, SurveyConfig

__all__ = ["Survey", "SurveyConfig", "open_survey"]


def __getattr__(name: str) -> Any:
    # Lazy: every CLI stage imports sitemap.io.atomic, and the survey base class pulls in
    # scipy.spatial (~1 s of start-up) that only the survey readers need.
    if name in ("Survey", "SurveyConfig"):
        from sitemap.io import survey

        return getattr(survey, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def open_survey(
    path: str | Path,
    cloud_topic: str | None = None,
    gps_topic: str | None = None,
    config: SurveyConfig | None = None,
) -> Survey:
    """Open a survey directory, a ROS 1 ``.bag``, or a ROS 2 bag (directory, ``.db3``, ``.mcap``).

    ``config`` replaces the survey's own ``survey.yaml``. Topics are found by
    message type unless named.
    """
    path = Path(path)
    if not path.exists():
        raise SitemapError("survey not found", path)
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        from sitemap.io.survey_dir import SurveyDir

        if cloud_topic or gps_topic:
            raise SitemapError("topics can only be chosen for a bag, not a survey directory", path)
        return SurveyDir(path, config=config)
    if path.is_dir() or path.suffix.lower() in (".bag", ".db3", ".mcap"):
        from sitemap.io.rosbag import RosBagSurvey

        return RosBagSurvey(path, cloud_topic=cloud_topic, gps_topic=gps_topic, config=config)
    raise SitemapError(
        "unknown survey type: expected a survey directory (scans/, gps.csv), a ROS 1 .bag, or a ROS 2 bag (directory, .db3 or .mcap)",
        path,
    )
