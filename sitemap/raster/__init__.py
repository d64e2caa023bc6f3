"""Rasters from point clouds: gridding, ground filter, traversability, hole filling."""

from typing import Any

__all__ = ["RasterConfig"]


def __getattr__(name: str) -> Any:
    # Lazy: the reading worker processes import sitemap.raster.readpass only, and
    # pydantic (behind the config) costs them ~0.2 s of start-up.
    if name == "RasterConfig":
        from sitemap.raster.config import RasterConfig

        return RasterConfig
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
