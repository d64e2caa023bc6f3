"""Benchmark: `sitemap rasterize` vs GDAL's `gdal_grid` vs the bare LAZ decode, side by side.

One cloud (the analytic test site of tests/test_raster_site.py, 40 m x 30 m, densified
to N points, ECEF LAZ like map.laz) is processed by:

- ``decode``: laspy reading the LAZ in chunks, x/y/z only, with the same reader
  sitemap uses (lazrs in parallel, only the x/y/z layers decompressed): the floor;
- ``sitemap``: ``sitemap rasterize`` (all 12 bands, PNG, report), ``--workers 2`` and
  ``--workers 1`` (one process: lazrs decodes on both cores, the rest on one), with
  the exact transform, and with 4x the default chunk (1 M points); these and the decode run
  ``--repeat`` times (default 2) interleaved, the fastest of each kept;
- ``gdal_grid``: ``-a maximum`` and ``-a nearest`` at 0.1 m (radius = half the cell
  diagonal) on the same points in UTM (a CSV read through an OGR VRT: gdal_grid reads
  vector data only; the conversion is not timed).

Each runs in its own process; wall time, CPU time (user + system of the process and
everything it started, from the kernel's child rusage) and peak RSS (psutil, process
tree) are measured, and the load average of the machine before and after (it is
shared: other jobs inflate wall times, CPU times much less). ``python -m bench.bench_rasterize [--points N] [--full]`` (default 5 M,
``--full`` 20 M). Writes bench/results/rasterize.json (``--full``: rasterize_full.json).

``--wide``: the wide site (156 m x 156 m, 2.46 M cells at 0.1 m, 8.4 M points, walls 45 m beyond
the dense core; :func:`make_wide_cloud`), where the grid and not the points sets the cost: the bare
decode, a plain chain (decode -> pyproj ECEF -> UTM -> highest point per cell, :data:`PLAIN`) and
``sitemap rasterize`` with ``-j N`` and ``-j 1`` (bands checked bit-identical), interleaved, with
the stage's phase and per-band timings. Writes bench/results/rasterize_wide.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def _measure(cmd: list[str], env: dict | None = None) -> dict:
    """Wall time, CPU time and peak RSS (MiB) of a command and its children."""
    import resource

    try:
        import psutil
    except ImportError:  # the bench extra, not a runtime dependency
        raise SystemExit("bench: psutil is missing; pip install -e '.[bench]'") from None

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = psutil.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    peak = 0
    while proc.poll() is None:
        try:
            rss = proc.memory_info().rss + sum(c.memory_info().rss for c in proc.children(recursive=True))
            peak = max(peak, rss)
        except psutil.Error:
            pass
        time.sleep(0.02)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])} failed ({proc.returncode}): {err.strip()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"seconds": wall, "cpu_seconds": cpu, "peak_rss_mib": peak / 2**20}


def make_cloud(path: Path, n_points: int, seed: int = 0) -> None:
    sys.path.insert(0, str(REPO / "tests"))
    from test_raster_site import BOUNDS, AnalyticSite, write_ecef_laz
    from test_raster_site import make_cloud as site_cloud

    site = AnalyticSite()
    x0, y0, x1, y1 = BOUNDS
    density = n_points / ((x1 - x0) * (y1 - y0)) / 1.035  # faces add ~3.5 %
    write_ecef_laz(path, site_cloud(site, density=density, seed=seed), site.frame)


# The wide site: a dense 70 m x 70 m core (the analytic site and the terrain round it), a
# sparse ground apron out to +-78 m and four 3 m walls on its edge, 45 m beyond the core:
# 156 m x 156 m, 2.4 M cells at 0.1 m, most of them nearly empty (a survey map whose
# scanner saw far walls). The grid's size, not the point count, sets the band cost.
WIDE_CORE, WIDE_HALF, WIDE_WALL_H = 35.0, 78.0, 3.0


def make_wide_cloud(path: Path, n_points: int, seed: int = 0) -> None:
    sys.path.insert(0, str(REPO / "tests"))
    from test_raster_site import NOISE, AnalyticSite, write_ecef_laz

    site = AnalyticSite()
    rng = np.random.default_rng(seed)
    c, h = WIDE_CORE, WIDE_HALF
    n_apron = n_points // 10
    n_wall = n_points // 50
    n_core = n_points - n_apron - n_wall
    x, y = rng.uniform(-c, c, n_core), rng.uniform(-c, c, n_core)
    core = np.column_stack([x, y, site.top_height(x, y)])
    x, y = rng.uniform(-h, h, 2 * n_apron), rng.uniform(-h, h, 2 * n_apron)
    out = (np.abs(x) > c) | (np.abs(y) > c)
    x, y = x[out][:n_apron], y[out][:n_apron]
    apron = np.column_stack([x, y, site.ground_height(x, y)])
    side, u, v = rng.integers(0, 4, n_wall), rng.uniform(-h, h, n_wall), rng.random(n_wall)
    wx = np.where(side == 0, -h, np.where(side == 1, h, u))
    wy = np.where(side == 2, -h, np.where(side == 3, h, u))
    wall = np.column_stack([wx, wy, site.ground_height(wx, wy) + v * WIDE_WALL_H])
    pts = np.vstack([core, apron, wall])
    pts[:, 2] += rng.normal(0.0, NOISE, len(pts))
    write_ecef_laz(path, pts, site.frame)


def gdal_inputs(laz: Path, work: Path, res: float) -> tuple[Path, list[str]]:
    """CSV + VRT of the points in the grid CRS, and gdal_grid's extent/size arguments."""
    import laspy

    from sitemap.raster.gridcrs import choose_grid_crs
    from sitemap.raster.reproject import Reprojector
    from sitemap.raster.source import open_cloud

    src = open_cloud(laz)
    s, g, _, heights = choose_grid_crs(src, None)
    rp = Reprojector(s, g, z_to_m=heights.z_to_m)
    csv = work / "points.csv"
    xmin = ymin = np.inf
    xmax = ymax = -np.inf
    with open(csv, "w") as fh, laspy.open(laz) as reader:
        fh.write("x,y,z\n")
        for chunk in reader.chunk_iterator(1_000_000):
            x, y, z = rp(np.asarray(chunk.x), np.asarray(chunk.y), np.asarray(chunk.z))
            xmin, xmax, ymin, ymax = min(xmin, x.min()), max(xmax, x.max()), min(ymin, y.min()), max(ymax, y.max())
            np.savetxt(fh, np.column_stack([x, y, z]), fmt="%.3f", delimiter=",")
    vrt = work / "points.vrt"
    vrt.write_text(
        f'<OGRVRTDataSource><OGRVRTLayer name="points"><SrcDataSource>{csv}</SrcDataSource>'
        '<GeometryType>wkbPoint</GeometryType><GeometryField encoding="PointFromColumns" x="x" y="y" z="z"/>'
        "</OGRVRTLayer></OGRVRTDataSource>"
    )
    x0, x1 = np.floor(xmin / res) * res, np.ceil(xmax / res) * res
    y0, y1 = np.floor(ymin / res) * res, np.ceil(ymax / res) * res
    w, h = int(round((x1 - x0) / res)), int(round((y1 - y0) / res))
    return vrt, ["-txe", f"{x0:.3f}", f"{x1:.3f}", "-tye", f"{y0:.3f}", f"{y1:.3f}", "-outsize", str(w), str(h)]


DECODE = (
    "import sys, laspy\n"
    "sel = laspy.DecompressionSelection.XY_RETURNS_CHANNEL | laspy.DecompressionSelection.Z\n"
    "n = 0\n"
    "with laspy.open(sys.argv[1], laz_backend=laspy.LazBackend.LazrsParallel, decompression_selection=sel) as r:\n"
    "    for c in r.chunk_iterator(250_000):\n"
    "        x, y, z = c.x, c.y, c.z\n"
    "        n += len(x)\n"
)


# The plain chain: what a hand-written script does (decode, pyproj ECEF -> UTM, the highest
# point per cell), the yardstick of the wide case. One band, no filtering, no files.
PLAIN = (
    "import sys, laspy, numpy as np\n"
    "from pyproj import Transformer\n"
    "sel = laspy.DecompressionSelection.XY_RETURNS_CHANNEL | laspy.DecompressionSelection.Z\n"
    "tr = Transformer.from_crs('EPSG:4978', 'EPSG:32632', always_xy=True)\n"
    "xs, ys, zs = [], [], []\n"
    "with laspy.open(sys.argv[1], laz_backend=laspy.LazBackend.LazrsParallel, decompression_selection=sel) as r:\n"
    "    for c in r.chunk_iterator(250_000):\n"
    "        x, y, z = tr.transform(np.asarray(c.x), np.asarray(c.y), np.asarray(c.z))\n"
    "        xs.append(x); ys.append(y); zs.append(z)\n"
    "x, y, z = np.concatenate(xs), np.concatenate(ys), np.concatenate(zs)\n"
    "res = 0.1\n"
    "i, j = np.floor(x / res).astype(np.int64), np.floor(y / res).astype(np.int64)\n"
    "i0, j1 = i.min(), j.max()\n"
    "cols, rows = int(i.max() - i0 + 1), int(j1 - j.min() + 1)\n"
    "top = np.full(rows * cols, -np.inf)\n"
    "np.maximum.at(top, (j1 - j) * cols + (i - i0), z)\n"
    "top[np.isinf(top)] = np.nan\n"
    "print(rows * cols, np.isfinite(top).sum())\n"
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_rasterize", description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=None, help="cloud size (default 5e6; --full: 2e7)")
    ap.add_argument("--full", action="store_true", help="the issue's 20 M point cloud")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-gdal", action="store_true", help="skip gdal_grid")
    ap.add_argument("--repeat", type=int, default=2, help="runs of decode and sitemap (interleaved; the fastest is kept)")
    ap.add_argument("--wide", action="store_true", help="the wide site (156 m x 156 m, 2.4 M cells, 8 M points) against the plain chain")
    ap.add_argument("--keep", type=Path, default=None, help="(--wide) keep the cloud and the site directories here")
    args = ap.parse_args(argv or [])
    if args.wide:
        return main_wide(args)
    n = args.points or (20_000_000 if args.full else 5_000_000)
    res = 0.1
    work = Path(tempfile.mkdtemp(prefix="bench-rasterize-"))
    try:
        laz = work / "map.laz"
        t = time.perf_counter()
        make_cloud(laz, n)
        import laspy

        n = laspy.open(laz).header.point_count
        print(f"cloud: {n:,} points, {laz.stat().st_size / 2**20:.0f} MiB LAZ (made in {time.perf_counter() - t:.0f} s)", flush=True)
        rows: dict[str, dict] = {}
        load_before = os.getloadavg()
        sm = shutil.which("sitemap") or str(Path(sys.executable).with_name("sitemap"))

        def sitemap_cmd(site: str, *extra: str) -> list[str]:
            return [sm, "rasterize", str(laz), "--site", str(work / site), "--quiet", *extra]

        ours = f"sitemap rasterize (-j {args.workers})"
        # The cheap runs twice, interleaved, keeping the faster of each (the machine is shared).
        runs = {
            "decode (laspy, floor)": [sys.executable, "-c", DECODE, str(laz)],
            ours: sitemap_cmd("site", "--workers", str(args.workers)),
            "sitemap rasterize (-j 1)": sitemap_cmd("site1", "--workers", "1"),
            f"sitemap rasterize (-j {args.workers}) --exact-transform": sitemap_cmd("site3", "--workers", str(args.workers), "--exact-transform"),
            f"sitemap rasterize (-j {args.workers}), 4x chunk (1 M)": sitemap_cmd("site2", "--workers", str(args.workers), "--chunk-size", str(1_000_000)),
        }
        for rep in range(args.repeat):
            for name, cmd in runs.items():
                m = _measure(cmd)
                print(f"  {name}: {m['seconds']:.2f} s, {m['cpu_seconds']:.2f} CPU s", flush=True)
                seen = rows.get(name, {})
                walls, cpus = seen.get("all_seconds", []) + [m["seconds"]], seen.get("all_cpu_seconds", []) + [m["cpu_seconds"]]
                best = m if not seen or m["seconds"] < seen["seconds"] else {k: seen[k] for k in ("seconds", "cpu_seconds", "peak_rss_mib")}
                rows[name] = {**best, "repeats": rep + 1, "all_seconds": walls, "all_cpu_seconds": cpus}
        rep = json.loads((work / "site" / "rasterize_report.json").read_text())
        if not args.no_gdal and shutil.which("gdal_grid"):
            vrt, ext = gdal_inputs(laz, work, res)
            r = f"{res * 0.7072:.4f}"
            for alg in ("maximum", "nearest"):
                rows[f"gdal_grid -a {alg}"] = _measure(
                    ["gdal_grid", "-q", "-a", f"{alg}:radius1={r}:radius2={r}", *ext, "-ot", "Float32", "-l", "points", str(vrt), str(work / f"gg_{alg}.tif")]
                )
        load_after = os.getloadavg()
        for v in rows.values():
            v["points_per_s"] = n / v["seconds"]
        ours_row = rows[ours]
        floor = rows["decode (laspy, floor)"]
        print(f"\nload average (1, 5, 15 min) before {load_before}, after {load_after}; {os.cpu_count()} CPUs")
        print(f"{'run':46s} {'seconds':>8s} {'CPU s':>7s} {'Mpts/s':>8s} {'peak MiB':>9s} {'vs sitemap':>10s}")
        for name, v in rows.items():
            print(
                f"{name:46s} {v['seconds']:8.2f} {v['cpu_seconds']:7.2f} {v['points_per_s'] / 1e6:8.2f} "
                f"{v['peak_rss_mib']:9.0f} {v['seconds'] / ours_row['seconds']:9.2f}x"
            )
        summary = {
            "points": n,
            "resolution_m": res,
            "grid_cells": rep["cells"],
            "workers": args.workers,
            "cpu_count": os.cpu_count(),
            "load_average_before": list(load_before),
            "load_average_after": list(load_after),
            "runs": rows,
            "ratios": {
                "sitemap_over_decode_time": ours_row["seconds"] / floor["seconds"],
                "sitemap_over_decode_cpu": ours_row["cpu_seconds"] / floor["cpu_seconds"],
                "sitemap_j1_over_decode_time": rows["sitemap rasterize (-j 1)"]["seconds"] / floor["seconds"],
                "sitemap_j1_over_decode_cpu": rows["sitemap rasterize (-j 1)"]["cpu_seconds"] / floor["cpu_seconds"],
                **{f"speedup_vs_{k.split()[-1]}": rows[k]["seconds"] / ours_row["seconds"] for k in rows if k.startswith("gdal_grid")},
                **{f"cpu_speedup_vs_{k.split()[-1]}": rows[k]["cpu_seconds"] / ours_row["cpu_seconds"] for k in rows if k.startswith("gdal_grid")},
                **{
                    f"j1_speedup_vs_{k.split()[-1]}": rows[k]["seconds"] / rows["sitemap rasterize (-j 1)"]["seconds"]
                    for k in rows
                    if k.startswith("gdal_grid")
                },
                **{
                    f"j1_cpu_speedup_vs_{k.split()[-1]}": rows[k]["cpu_seconds"] / rows["sitemap rasterize (-j 1)"]["cpu_seconds"]
                    for k in rows
                    if k.startswith("gdal_grid")
                },
            },
            "goals": {"speedup_vs_gdal_grid": ">= 5", "sitemap_over_decode_time": "<= 2"},
            "sitemap_phase_timings_s": rep["timings"],
        }
        print("\n" + json.dumps(summary["ratios"], indent=1))
        out = HERE / "results" / ("rasterize_full.json" if args.full else "rasterize.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"wrote {out}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def _interleaved(runs: dict[str, list[str]], repeat: int, after=None) -> dict[str, dict]:
    """Each command ``repeat`` times, interleaved; the fastest run of each is kept (all in the row)."""
    rows: dict[str, dict] = {}
    for rep in range(repeat):
        for name, cmd in runs.items():
            m = _measure(cmd)
            extra = after(name) if after else {}
            print(f"  {name}: {m['seconds']:.2f} s, {m['cpu_seconds']:.2f} CPU s", flush=True)
            seen = rows.get(name, {})
            walls, cpus = seen.get("all_seconds", []) + [m["seconds"]], seen.get("all_cpu_seconds", []) + [m["cpu_seconds"]]
            best = {**m, **extra} if not seen or m["seconds"] < seen["seconds"] else {k: v for k, v in seen.items() if not k.startswith("all_")}
            rows[name] = {**best, "repeats": rep + 1, "all_seconds": walls, "all_cpu_seconds": cpus}
    return rows


def main_wide(args: argparse.Namespace) -> int:
    """The wide case: the whole stage against the bare decode and the plain chain, per-band costs."""
    n = args.points or 8_400_000
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench-rasterize-wide-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        laz = work / "map.laz"
        t = time.perf_counter()
        if not laz.exists():
            make_wide_cloud(laz, n)
        import laspy

        n = laspy.open(laz).header.point_count
        print(f"wide cloud: {n:,} points, {laz.stat().st_size / 2**20:.0f} MiB LAZ (ready in {time.perf_counter() - t:.0f} s)", flush=True)
        sm = shutil.which("sitemap") or str(Path(sys.executable).with_name("sitemap"))
        j = args.workers
        runs = {
            "decode (laspy, floor)": [sys.executable, "-c", DECODE, str(laz)],
            "plain chain (decode, pyproj, max per cell)": [sys.executable, "-c", PLAIN, str(laz)],
            f"sitemap rasterize (-j {j})": [sm, "rasterize", str(laz), "--site", str(work / "site"), "--quiet", "--workers", str(j)],
            "sitemap rasterize (-j 1)": [sm, "rasterize", str(laz), "--site", str(work / "site1"), "--quiet", "--workers", "1"],
        }
        sites = {f"sitemap rasterize (-j {j})": "site", "sitemap rasterize (-j 1)": "site1"}

        def stage(name: str) -> dict:
            if name not in sites:
                return {}
            rep = json.loads((work / sites[name] / "rasterize_report.json").read_text())
            return {"stage_timings_s": rep["timings"], "grid_cells": rep["cells"], "grid_shape": rep["shape"]}

        load_before = os.getloadavg()
        rows = _interleaved(runs, args.repeat, stage)
        load_after = os.getloadavg()
        same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(_bands(work / "site" / "terrain.tif"), _bands(work / "site1" / "terrain.tif")))
        ours, floor, plain = rows[f"sitemap rasterize (-j {j})"], rows["decode (laspy, floor)"], rows["plain chain (decode, pyproj, max per cell)"]
        print(f"\nload average (1, 5, 15 min) before {load_before}, after {load_after}; {os.cpu_count()} CPUs")
        print(f"{'run':46s} {'seconds':>8s} {'CPU s':>7s} {'peak MiB':>9s}")
        for name, v in rows.items():
            print(f"{name:46s} {v['seconds']:8.2f} {v['cpu_seconds']:7.2f} {v['peak_rss_mib']:9.0f}")
        ratios = {
            "sitemap_over_plain_time": ours["seconds"] / plain["seconds"],
            "sitemap_over_plain_cpu": ours["cpu_seconds"] / plain["cpu_seconds"],
            "sitemap_over_decode_time": ours["seconds"] / floor["seconds"],
            "sitemap_over_decode_cpu": ours["cpu_seconds"] / floor["cpu_seconds"],
            "stage_over_plain_time": ours["stage_timings_s"]["total_s"] / plain["seconds"],
            "stage_over_decode_time": ours["stage_timings_s"]["total_s"] / floor["seconds"],
        }
        summary = {
            "case": "wide",
            "points": n,
            "seed": 0,
            "resolution_m": 0.1,
            "grid_cells": ours["grid_cells"],
            "grid_shape": ours["grid_shape"],
            "workers": j,
            "cpu_count": os.cpu_count(),
            "load_average_before": list(load_before),
            "load_average_after": list(load_after),
            "bands_identical_j1_vs_j": same,
            "runs": rows,
            "ratios": ratios,
            "goals": {"sitemap_over_plain_time": "<= 1.5", "sitemap_over_decode_time": "<= 3"},
        }
        print("\n" + json.dumps({**ratios, "bands_identical_j1_vs_j": same}, indent=1))
        print(f"stage timings (-j {j}): {json.dumps(ours['stage_timings_s'])}")
        out = HERE / "results" / "rasterize_wide.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"wrote {out}")
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


def _bands(path: Path) -> list[np.ndarray]:
    import rasterio

    with rasterio.open(path) as src:
        return [src.read(i) for i in range(1, src.count + 1)]


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
