"""Registration: LiDAR sweeps + GPS -> georeferenced trajectory and map (``sitemap register``).

    from sitemap.io import open_survey
    from sitemap.registration import RegisterConfig, register
    result = register(open_survey("survey/"), RegisterConfig())
    result.trajectory      # Trajectory, ECEF, a pose a used sweep
    result.map_ecef        # N x 3 float64
    result.report          # what register_report.json holds

Modules: ``odometry`` (KISS-ICP), ``gps`` (time alignment, noise, interpolation),
``graph`` (GTSAM), ``loops`` (submap ICP), ``mapping`` (voxel map), and the stage's steps ``odometry_pass``,
``georeference``, ``map_pass``, ``report``, run by ``pipeline``.
See docs/registration.md.
"""

from __future__ import annotations

from typing import Any

from sitemap.registration.config import RegisterConfig

__all__ = ["RegisterConfig", "RegistrationResult", "register"]


def __getattr__(name: str) -> Any:
    # The pipeline pulls in GTSAM, open3d and KISS-ICP: import it only when asked for.
    if name in ("register", "RegistrationResult"):
        from sitemap.registration import pipeline

        return getattr(pipeline, name)
    raise AttributeError(name)
