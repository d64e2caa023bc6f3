"""SiteGrid: one georeferenced grid holding named layers.

The one currency between rasters, layers and planners (the role grid_map plays
in the paper's system). It is read from and written to a multi-band GeoTIFF whose
band descriptions are the layer names, so ``gdalinfo`` and QGIS show them.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from pyproj import CRS
from rasterio.enums import Resampling
from rasterio.io import MemoryFile

from sitemap.errors import SitemapError
from sitemap.io.atomic import atomic_path

NODATA = np.float32(np.nan)
MEMORY_TEMP_BYTES = 256 << 20  # a COG's uncompressed source up to this size is built in memory (RSS), larger on disk


@dataclass
class SiteGrid:
    """A north-up grid: ``transform`` maps (col, row) to CRS (x, y) of the cell's top-left corner.

    Layers are 2-D arrays of ``shape`` (rows, cols). Float layers use NaN for
    "no data"; integer layers carry their own meaning (e.g. mask codes, 0/1).
    """

    crs: CRS
    transform: Affine
    shape: tuple[int, int]
    layers: dict[str, np.ndarray] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)  # band name -> GDAL unit ("m", "degree"...)

    # -- geometry -----------------------------------------------------------------
    @classmethod
    def from_bounds(cls, crs: CRS, bounds: tuple[float, float, float, float], resolution: float) -> SiteGrid:
        """A grid covering ``bounds`` (xmin, ymin, xmax, ymax) whose origin is snapped to
        whole multiples of ``resolution``, so grids of one site line up cell for cell."""
        if not (resolution > 0 and math.isfinite(resolution)):
            raise SitemapError(f"resolution must be > 0, got {resolution}")
        xmin, ymin, xmax, ymax = bounds
        x0 = math.floor(xmin / resolution) * resolution
        y1 = math.ceil(ymax / resolution) * resolution
        if y1 == ymax:
            y1 += resolution if ymax == ymin else 0.0
        cols = max(1, int(math.ceil((xmax - x0) / resolution - 1e-9)) + (1 if xmax == x0 else 0))
        rows = max(1, int(math.ceil((y1 - ymin) / resolution - 1e-9)) + (1 if ymin == y1 else 0))
        return cls(CRS.from_user_input(crs), Affine(resolution, 0.0, x0, 0.0, -resolution, y1), (rows, cols))

    @property
    def resolution(self) -> float:
        return float(self.transform.a)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        rows, cols = self.shape
        x0, y1 = self.transform.c, self.transform.f
        return (x0, y1 + self.transform.e * rows, x0 + self.transform.a * cols, y1)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y) arrays of cell-centre coordinates, each of ``shape``."""
        rows, cols = self.shape
        xs = self.transform.c + (np.arange(cols) + 0.5) * self.transform.a
        ys = self.transform.f + (np.arange(rows) + 0.5) * self.transform.e
        return np.meshgrid(xs, ys)

    def rowcol(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of the cells containing points (may be out of range)."""
        col = np.floor((np.asarray(x, dtype=np.float64) - self.transform.c) / self.transform.a).astype(np.int64)
        row = np.floor((np.asarray(y, dtype=np.float64) - self.transform.f) / self.transform.e).astype(np.int64)
        return row, col

    def xy(self, row: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates of (row, col)."""
        x = self.transform.c + (np.asarray(col) + 0.5) * self.transform.a
        y = self.transform.f + (np.asarray(row) + 0.5) * self.transform.e
        return x, y

    def like(self, layers: dict[str, np.ndarray] | None = None) -> SiteGrid:
        """A grid with the same georeferencing and the given layers."""
        return SiteGrid(self.crs, self.transform, self.shape, dict(layers or {}), dict(self.tags), dict(self.units))

    def same_grid(self, other: SiteGrid) -> bool:
        return self.shape == other.shape and self.transform.almost_equals(other.transform) and self.crs == other.crs

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.layers[name]
        except KeyError:
            raise SitemapError(f"grid has no layer '{name}' (has: {', '.join(self.layers) or 'none'})") from None

    def __setitem__(self, name: str, value: np.ndarray) -> None:
        value = np.asarray(value)
        if value.shape != tuple(self.shape):
            raise ValueError(f"layer {name} has shape {value.shape}, grid is {self.shape}")
        self.layers[name] = value

    def __contains__(self, name: str) -> bool:
        return name in self.layers

    # -- files --------------------------------------------------------------------
    def write(
        self,
        path: str | Path,
        names: Iterable[str] | None = None,
        cog: bool = False,
        dtype: str = "float32",
        overviews: bool = True,
        colormap: dict[int, tuple[int, int, int, int]] | None = None,
    ) -> Path:
        """Write layers as one multi-band GeoTIFF (tiled, deflate, NaN nodata, band names, units).

        All bands share ``dtype`` (GeoTIFF needs one type per file); integer layers
        are stored exactly in float32 (codes and counts are far below 2**24).
        ``colormap`` (code -> RGBA) is a colour table for a single integer band (a TIFF
        palette belongs to a one-band file); overviews of such a band are nearest, not averages.

        ``cog=True`` writes a Cloud-Optimized GeoTIFF the way rio-cogeo does: the bands
        and their overviews (built once) go to an uncompressed temporary GeoTIFF, which
        GDAL's GTiff driver copies with ``COPY_SRC_OVERVIEWS`` into the COG layout (IFDs
        first, overviews before the full resolution, tiles in order), band-interleaved
        and compressed once, on all cores. GDAL's own COG driver (3.10) interleaves pixels: for 12
        float bands it wrote 2-3x slower and 20 % bigger (``python -m bench.bench_outputs``).
        """
        path = Path(path)
        names = list(names or self.layers)
        if not names:
            raise ValueError("no layers to write")
        is_float = dtype.startswith("float")
        if colormap is not None and (len(names) != 1 or is_float):
            raise ValueError("a colour table needs one integer band")
        resampling = "average" if is_float else "nearest"
        rows, cols = self.shape
        # GDAL tiles must be multiples of 16; small rasters use one small tile.
        block = (min(256, 16 * math.ceil(cols / 16)), min(256, 16 * math.ceil(rows / 16)))
        # Deflate level 1: a third of level 6's CPU (5.2 -> 1.8 s for 12 bands of 2.5 M cells)
        # for a file ~6 % larger; the write was a fifth of a wide site's rasterize.
        compression = dict(compress="deflate", predictor=3 if is_float else 2, zlevel=1)
        profile = dict(
            driver="GTiff",
            width=cols,
            height=rows,
            count=len(names),
            dtype=dtype,
            crs=self.crs.to_wkt(),
            transform=self.transform,
            nodata=float("nan") if is_float else None,
            tiled=True,
            blockxsize=block[0],
            blockysize=block[1],
            interleave="band",
            BIGTIFF="IF_SAFER",
            **({} if cog else compression),
        )
        # Bands and overviews of the COG's uncompressed source in GDAL's memory file system
        # (no disk round trip) unless they are large; the copy compresses tiles on all cores
        # (the same bytes as one thread: tiles are compressed independently, written in order).
        raw_bytes = rows * cols * len(names) * np.dtype(dtype).itemsize * 4 // 3
        threads = str(os.cpu_count() or 1)
        with atomic_path(path) as tmp, contextlib.ExitStack() as stack:
            if not cog:
                src_tmp = str(tmp)
            elif raw_bytes <= MEMORY_TEMP_BYTES:
                src_tmp = stack.enter_context(MemoryFile()).name
            else:
                src_tmp = str(tmp.with_name(tmp.name + ".raw.tif"))
            try:
                with rasterio.open(src_tmp, "w", **profile) as dst:
                    for i, name in enumerate(names, start=1):
                        dst.write(np.asarray(self[name]).astype(dtype, copy=False), i)
                        dst.set_band_description(i, name)
                        if self.units.get(name):
                            dst.set_band_unit(i, self.units[name])
                    if colormap is not None:
                        dst.write_colormap(1, colormap)
                    dst.update_tags(**self.tags)
                    if overviews and min(rows, cols) >= 512:
                        factors = [f for f in (2, 4, 8, 16, 32) if min(rows, cols) // f >= 128]
                        if factors:
                            dst.build_overviews(factors, Resampling[resampling])
                            dst.update_tags(ns="rio_overview", resampling=resampling)
                if cog:
                    from rasterio.shutil import copy as rio_copy

                    rio_copy(
                        src_tmp,
                        tmp,
                        driver="GTiff",
                        COPY_SRC_OVERVIEWS="YES",
                        TILED="YES",
                        BLOCKXSIZE=block[0],
                        BLOCKYSIZE=block[1],
                        INTERLEAVE="BAND",
                        COMPRESS="DEFLATE",
                        PREDICTOR=compression["predictor"],
                        ZLEVEL=compression["zlevel"],
                        BIGTIFF="IF_SAFER",
                        NUM_THREADS=threads,
                    )
            except rasterio.errors.RasterioIOError as exc:
                raise SitemapError(f"cannot write GeoTIFF ({exc})", path) from exc
            finally:
                if cog and not src_tmp.startswith("/vsimem/") and Path(src_tmp).exists():
                    Path(src_tmp).unlink()
        return path

    @classmethod
    def read(cls, path: str | Path, names: Iterable[str] | None = None) -> SiteGrid:
        """Read a GeoTIFF written by :meth:`write` (band descriptions become layer names)."""
        path = Path(path)
        if not path.exists():
            raise SitemapError("file not found", path)
        try:
            with rasterio.open(path) as src:
                if src.crs is None:
                    raise SitemapError("GeoTIFF has no CRS", path)
                descs = [d or f"band{i}" for i, d in enumerate(src.descriptions, start=1)]
                want = list(names) if names is not None else descs
                missing = [n for n in want if n not in descs]
                if missing:
                    raise SitemapError(f"GeoTIFF lacks band(s) {', '.join(missing)} (has: {', '.join(descs)})", path)
                layers = {n: src.read(descs.index(n) + 1) for n in want}
                units = {d: u for d, u in zip(descs, src.units) if u and d in want}
                return cls(CRS.from_wkt(src.crs.to_wkt()), src.transform, (src.height, src.width), layers, dict(src.tags()), units)
        except rasterio.errors.RasterioIOError as exc:
            raise SitemapError(f"cannot read GeoTIFF ({exc})", path) from exc
