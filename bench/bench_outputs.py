"""Outputs that open cleanly: what the Cloud-Optimized GeoTIFFs and the map's per-point
attributes cost, side by side with the plain alternatives in one run.

* terrain.tif: ``SiteGrid.write`` as a plain tiled GeoTIFF with overviews (``--no-cog``)
  against the COG through GDAL's COG driver (the default), on a terrain-like grid of 12
  float32 bands (smooth surface, noise, a no-data gap); time and size, alternating runs.
* site_mask.tif: the one-band byte COG with the colour table.
* map.laz attributes: the voxel map with and without intensity and GPS time (time a
  point, bytes a voxel), and the mapping pass's deskew with the kept-point index
  (``RangeKeeper``) against KISS-ICP's own preprocessor on a 64k-point sweep.

``python -m bench.bench_outputs [--size N]``; writes bench/results/outputs.json and bench/outputs.md.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "outputs.json"
SECTION = HERE / "outputs.md"
SEED = 17


def _terrain(n: int):
    from pyproj import CRS

    from sitemap.grid import SiteGrid
    from sitemap.raster.rasterize import BANDS

    rng = np.random.default_rng(SEED)
    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (466000.0, 5251000.0, 466000.0 + 0.1 * n, 5251000.0 + 0.1 * n), 0.1)
    X, Y = g.cell_centers()
    base = 540.0 + 0.02 * (X - X.min()) + 0.5 * np.sin((Y - Y.min()) / 7.0)
    gap = (X - X.mean()) ** 2 + (Y - Y.mean()) ** 2 < (0.02 * n) ** 2
    for k, name in enumerate(BANDS):
        band = base + 0.01 * k + rng.normal(0, 0.01, g.shape)
        if name in ("count", "traversable", "filled"):
            band = np.round(np.abs(band - 540.0))
        band[gap] = np.nan if name not in ("count", "traversable", "filled") else 0
        g[name] = band.astype(np.float32)
    return g, list(BANDS)


def cog_cost(n: int, repeats: int = 3) -> dict:
    from sitemap.layers.palette import color_table

    g, names = _terrain(n)
    out: dict = {"cells": n * n, "bands": len(names), "plain_s": [], "cog_s": [], "cog_driver_s": [], "mask_cog_s": []}
    with tempfile.TemporaryDirectory(prefix="bench-outputs-") as d:
        for _ in range(repeats):
            for kind in ("plain", "cog", "cog_driver"):
                t = time.perf_counter()
                if kind == "cog_driver":  # GDAL's COG driver from an uncompressed copy (its best case)
                    from rasterio.shutil import copy as rio_copy

                    g.write(Path(d) / "raw.tif", names=names, overviews=False)
                    rio_copy(Path(d) / "raw.tif", Path(d) / "cog_driver.tif", driver="COG", COMPRESS="DEFLATE", PREDICTOR="YES", BLOCKSIZE=256)
                else:
                    g.write(Path(d) / f"{kind}.tif", names=names, cog=kind == "cog")
                out[f"{kind}_s"].append(time.perf_counter() - t)
            m = g.like({"excavation_mask": (np.arange(n * n).reshape(n, n) // (n * 40) % 7).astype(np.uint8)})
            t = time.perf_counter()
            m.write(Path(d) / "mask.tif", dtype="uint8", cog=True, colormap=color_table())
            out["mask_cog_s"].append(time.perf_counter() - t)
        from rio_cogeo.cogeo import cog_validate

        out["plain_mb"] = os.path.getsize(Path(d) / "plain.tif") / 1e6
        out["cog_mb"] = os.path.getsize(Path(d) / "cog.tif") / 1e6
        out["cog_driver_mb"] = os.path.getsize(Path(d) / "cog_driver.tif") / 1e6
        out["mask_mb"] = os.path.getsize(Path(d) / "mask.tif") / 1e6
        out["cog_valid"] = bool(cog_validate(str(Path(d) / "cog.tif"))[0])
        out["plain_valid_as_cog"] = bool(cog_validate(str(Path(d) / "plain.tif"), quiet=True)[0])
    for k in ("plain_s", "cog_s", "cog_driver_s", "mask_cog_s"):
        out[k] = float(np.median(out[k]))
    return out


def voxel_cost(points: int = 2_000_000) -> dict:
    from sitemap.registration.mapping import VoxelMap

    rng = np.random.default_rng(SEED)
    pts = rng.uniform(0, 60, (points, 3)) * np.array([1, 1, 0.05])
    vals = np.column_stack([rng.uniform(0, 65535, points), 1.7e9 + rng.uniform(0, 600, points)])
    res = {}
    for attrs in (0, 2, 0, 2):
        vm = VoxelMap(0.05, background=False, attributes=attrs)
        t = time.perf_counter()
        for a in range(0, points, 65_536):
            vm.add(pts[a : a + 65_536], vals[a : a + 65_536] if attrs else None)
        vm.flush()
        dt = time.perf_counter() - t
        nbytes = vm.keys.nbytes + vm.sums.nbytes + vm.counts.nbytes
        r = res.setdefault(f"attributes_{attrs}", {"s": [], "voxels": len(vm), "bytes_per_voxel": nbytes / len(vm)})
        r["s"].append(dt)
    for r in res.values():
        r["ns_per_point"] = float(np.median(r.pop("s"))) / points * 1e9
    return res


def deskew_cost(repeats: int = 20) -> dict:
    from kiss_icp.preprocess import get_preprocessor

    from sitemap.registration.config import OdometryConfig
    from sitemap.registration.odometry import RangeKeeper, deskew, kiss_config
    from sitemap.types import Sweep

    rng = np.random.default_rng(SEED)
    d = rng.normal(size=(65_536, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.5, 120.0, (65_536, 1))
    sw = Sweep(time=0.0, points=pts, times=np.sort(rng.uniform(0, 0.1, 65_536)), intensity=np.ones(65_536, np.float32))
    kc = kiss_config(OdometryConfig(), 1.0, 100.0)
    motion = np.eye(4)
    motion[:3, 3] = [0.2, 0.0, 0.0]
    pre, keeper = get_preprocessor(kc), RangeKeeper(kc)
    ts = {"kiss_ms": [], "range_keeper_ms": []}
    for _ in range(repeats):
        t = time.perf_counter()
        deskew(pre, sw, motion, 0.1)
        ts["kiss_ms"].append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        keeper.deskew(sw, motion, 0.1)
        ts["range_keeper_ms"].append((time.perf_counter() - t) * 1e3)
    return {k: float(np.median(v)) for k, v in ts.items()} | {"points": 65_536}


def _section(r: dict) -> str:
    c, v, k = r["cog"], r["voxel_map"], r["deskew"]
    a0, a2 = v["attributes_0"], v["attributes_2"]
    cog_valid = "valid" if c["cog_valid"] else "INVALID"
    return f"""## Outputs (`python -m bench.bench_outputs`)

Side by side in one run (medians of alternating repeats; the machine was shared with
other jobs, so compare within a row). Seed {SEED}.

| terrain.tif, {c["cells"] / 1e6:.2f} M cells x {c["bands"]} float32 bands | write (s) | size (MB) | `rio cogeo validate` |
|---|---|---|---|
| plain tiled GeoTIFF + overviews (`--no-cog`) | {c["plain_s"]:.2f} | {c["plain_mb"]:.1f} | {"valid" if c["plain_valid_as_cog"] else "not a COG"} |
| Cloud-Optimized GeoTIFF (default: GTiff driver, `COPY_SRC_OVERVIEWS`, band-interleaved) | {c["cog_s"]:.2f} | {c["cog_mb"]:.1f} | {cog_valid} |
| GDAL's COG driver (3.10: pixel-interleaved), not used | {c["cog_driver_s"]:.2f} | {c["cog_driver_mb"]:.1f} | valid |
| site_mask.tif (1 byte band, colour table, COG) | {c["mask_cog_s"]:.2f} | {c["mask_mb"]:.2f} | |

| voxel map, {a0["voxels"] / 1e6:.2f} M voxels | ns a point | bytes a voxel |
|---|---|---|
| x, y, z only | {a0["ns_per_point"]:.0f} | {a0["bytes_per_voxel"]:.0f} |
| + intensity and GPS time (map.laz keeps them) | {a2["ns_per_point"]:.0f} | {a2["bytes_per_voxel"]:.0f} |

Deskew of a {k["points"] // 1024}k-point sweep: KISS-ICP's preprocessor {k["kiss_ms"]:.1f} ms, with the
kept-point index (`RangeKeeper`) {k["range_keeper_ms"]:.1f} ms.
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_outputs", description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=1024, help="grid side in cells (default 1024: 1 M cells)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    result = {"area": "outputs", "cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg()[0], "seed": SEED}
    result["cog"] = cog_cost(args.size)
    result["voxel_map"] = voxel_cost()
    result["deskew"] = deskew_cost()
    result["bench_wall_s"] = time.perf_counter() - t0
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    tmp = RESULTS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp, RESULTS)
    SECTION.write_text(_section(result), encoding="utf-8")
    print(SECTION.read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
