"""Throughput of `sitemap plan-batch --scheduler` on a real dask cluster of 1 and 2 worker
processes on this machine (``python -m bench.scaling [--sites N] [--repeats R]``).

Starts `dask scheduler` and `dask worker` processes on 127.0.0.1 (free ports), plans N
copies of one small site (60 x 40 m at 0.2 m, the layers test design) through the
scheduler's address, inputs by value, and alternates 1 and 2 workers R times so load
from other processes falls on both alike. Writes bench/results/scaling.json and prints
sites per minute; docs/scaling.md quotes the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.dask_processes import dask_processes

REPO = Path(__file__).resolve().parents[1]
KML = REPO / "tests" / "data" / "kml" / "ge_pro_testsite.kml"


def make_site(root: Path) -> Path:
    import numpy as np
    from pyproj import CRS
    from typer.testing import CliRunner

    from pipelines.cli import app
    from sitemap.grid import SiteGrid

    d = root / "site"
    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (466000.0, 5251000.0, 466060.0, 5251040.0), 0.2)
    for band in ("elevation", "ground"):
        g[band] = np.full(g.shape, 540.0, np.float32)
    g["traversable"] = np.ones(g.shape, np.float32)
    g.write(d / "terrain.tif")
    r = CliRunner().invoke(app, ["layers", str(KML), "--site", str(d), "--quiet"])
    if r.exit_code != 0:
        raise RuntimeError(r.output)
    return d


def run_batch(n_workers: int, sites_yaml: Path, out: Path, env: dict[str, str]) -> dict:
    with dask_processes(n_workers, env) as address:
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "pipelines.cli", "plan-batch", str(sites_yaml), "--out", str(out), "--scheduler", address, "--quiet"],
            env=env,
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    summary = json.loads((out / "summary.json").read_text())
    return {
        "workers": n_workers,
        "wall_s": wall,
        "sites": summary["sites"],
        "succeeded": summary["succeeded"],
        "site_time_s_median": statistics.median(x["time_s"] for x in summary["per_site"]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.scaling")
    ap.add_argument("--sites", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]), "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    runs = []
    with tempfile.TemporaryDirectory(prefix="sitemap-scaling-") as tmp:
        root = Path(tmp)
        site = make_site(root)
        sites_yaml = root / "sites.yaml"
        sites_yaml.write_text("sites:\n" + "".join(f"  - {{name: s{i}, site: {site}}}\n" for i in range(args.sites)))
        for rep in range(args.repeats):
            for w in (1, 2):
                r = run_batch(w, sites_yaml, root / f"out_{rep}_{w}", env)
                r["sites_per_min"] = 60.0 * r["succeeded"] / r["wall_s"]
                runs.append(r)
                print(f"{w} worker(s): {r['succeeded']}/{r['sites']} sites in {r['wall_s']:.1f} s ({r['sites_per_min']:.2f} sites/min)", flush=True)
    by = {w: [r["sites_per_min"] for r in runs if r["workers"] == w] for w in (1, 2)}
    result = {
        "benchmark": "plan-batch throughput on a dask scheduler with 1 and 2 worker processes (127.0.0.1)",
        "sites": args.sites,
        "repeats": args.repeats,
        "cpus": os.cpu_count(),
        "runs": runs,
        "sites_per_min_median": {str(w): statistics.median(v) for w, v in by.items()},
        "speedup_2_over_1": statistics.median(by[2]) / statistics.median(by[1]),
    }
    out = REPO / "bench" / "results" / "scaling.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"speed-up 2 over 1 worker: {result['speedup_2_over_1']:.2f}; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
