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
    from test_raster_site import BOUNDS, AnalyticSite, make_cloud as site_cloud, write_ecef_laz

    site = AnalyticSite()
    x0, y0, x1, y1 = BOUNDS
    density = n_points / ((x1 - x0) * (y1 - y0)) / 1.035  # faces add ~3.5 %
    write_ecef_laz(path, site_cloud(site, density=density, seed=seed), site.frame)


def gdal_inputs(laz: Path, work: Path, res: float) -> tuple[Path, list[str]]:
    """CSV + VRT of the points in the grid CRS, and gdal_grid's extent/size arguments."""
    import laspy

    from sitemap.raster.source import Reprojector, choose_grid_crs, open_cloud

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_rasterize", description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=None, help="cloud size (default 5e6; --full: 2e7)")
    ap.add_argument("--full", action="store_true", help="the issue's 20 M point cloud")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-gdal", action="store_true", help="skip gdal_grid")
    ap.add_argument("--repeat", type=int, default=2, help="runs of decode and sitemap (interleaved; the fastest is kept)")
    args = ap.parse_args(argv or [])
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
            print(f"{name:46s} {v['seconds']:8.2f} {v['cpu_seconds']:7.2f} {v['points_per_s'] / 1e6:8.2f} {v['peak_rss_mib']:9.0f} {v['seconds'] / ours_row['seconds']:9.2f}x")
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
                **{f"j1_speedup_vs_{k.split()[-1]}": rows[k]["seconds"] / rows["sitemap rasterize (-j 1)"]["seconds"] for k in rows if k.startswith("gdal_grid")},
                **{f"j1_cpu_speedup_vs_{k.split()[-1]}": rows[k]["cpu_seconds"] / rows["sitemap rasterize (-j 1)"]["cpu_seconds"] for k in rows if k.startswith("gdal_grid")},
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


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
