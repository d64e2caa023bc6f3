"""Local planner benchmark: a whole plan simulated with `sitemap excavate`'s planner, beside the paper.

``python -m bench excavation`` runs the generated paper pit (15.6 m x 11.5 m x 1 m on flat
ground, a permanent dump east of it, unconstrained ground elsewhere; plan by the global
planner); ``--site DIR`` runs a site directory instead (site.tif + plan/plan.json, e.g. the
shipped sample after ``sitemap run``). Reports the acceptance metrics and the scoop
statistics beside the paper's real-machine run (0.45 m3 mean scoop, sigma 0.16, 380 scoops,
~32 s cycles, 4 h 25 min). Writes bench/results/excavation.json and bench/excavation.md.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PAPER = {"scoop_volume_mean_m3": 0.45, "scoop_volume_std_m3": 0.16, "scoops": 380, "cycle_time_s": 32.0, "time_h": 4 + 25 / 60}


def paper_pit():
    from pyproj import CRS

    from sitemap.grid import SiteGrid

    x0, y0 = 465_000.0, 5_247_000.0
    g = SiteGrid.from_bounds(CRS.from_epsg(32632), (x0 - 20, y0 - 15, x0 + 40, y0 + 25), 0.1)
    X, Y = g.cell_centers()
    lx, ly = X - x0, Y - y0
    pit = (lx >= 0) & (lx <= 15.6) & (ly >= 0) & (ly <= 11.5)
    mask = np.zeros(g.shape, dtype=np.float32)
    mask[pit] = 1
    mask[(lx >= 26) & (lx <= 34) & (ly >= -4) & (ly <= 15)] = 2
    g["elevation"] = np.full(g.shape, 410.0)
    g["target_elevation"] = np.where(pit, 409.0, 410.0)
    g["excavation_mask"] = mask
    g["occupancy"] = np.zeros(g.shape, dtype=np.float32)
    return g


def run(grid, plan, seed: int, strict: bool = False) -> dict:
    from planning.local import LocalPlannerConfig, SiteInputs, excavate, pose_inputs
    from planning.local.metrics import report

    site = SiteInputs.from_grid(grid)
    inputs = pose_inputs(plan, grid, plan.machine, site.dig)
    t0 = time.perf_counter()
    c0 = time.process_time()
    res = excavate(site, inputs, plan.machine, LocalPlannerConfig(temporary_dump=not strict), seed=seed)
    rep = report(site, inputs, res, 0.03)
    rep["wall_s"] = time.perf_counter() - t0
    rep["cpu_s"] = time.process_time() - c0
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench excavation")
    ap.add_argument("--site", type=Path, default=None, help="site directory with site.tif and plan/plan.json")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--strict", action="store_true", help="the strict rule: no temporary soil on dig ground a later pose digs")
    ap.add_argument("--out", default="excavation", help="results name (bench/results/NAME.json; NAME=excavation also writes bench/excavation.md)")
    ap.add_argument("--full", action="store_true", help="(no larger size; accepted for `python -m bench --full`)")
    args = ap.parse_args(argv)
    from planning.config import PlannerConfig
    from planning.coverage.planner import plan_site
    from planning.io.plan_json import from_json
    from sitemap.grid import SiteGrid
    from sitemap.machine import MachineProfile

    if args.site is not None:
        grid = SiteGrid.read(args.site / "site.tif")
        plan = from_json(args.site / "plan" / "plan.json")
        name = f"site directory {args.site.name}"
    else:
        grid = paper_pit()
        plan = plan_site(grid, MachineProfile(), PlannerConfig())
        name = "generated paper pit (15.6 x 11.5 x 1 m, dump east)"
    load0 = os.getloadavg()[0]
    rep = run(grid, plan, args.seed, args.strict)
    load1 = os.getloadavg()[0]
    out = {"site": name, "seed": args.seed, "load_average": [load0, load1], "paper": PAPER, "result": rep}
    (HERE / "results").mkdir(exist_ok=True)
    out["temporary_dump"] = not args.strict
    (HERE / "results" / f"{args.out}.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    md = render(out)
    if args.out != "excavation":
        print(md)
        return 0
    (HERE / "excavation.md").write_text(md, encoding="utf-8")
    print(md)
    return 0


def render(out: dict) -> str:
    """The BENCHMARKS.md section from a results document."""
    r, name, seed = out["result"], out["site"], out["seed"]
    load0, load1 = out["load_average"]
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(r["pose_reasons"].items()))
    soil = r["soil_on_forbidden_cells"]
    md = f"""## Local planner: a whole plan in simulation (`sitemap excavate`)

`python -m bench excavation` ({name}; `--site DIR` for a site directory such as the shipped
sample after `sitemap run`). The local planner and state machine of `planning.local` run every
base pose of the plan over the soil simulation; all metrics are measured on the final surface
against the site's own layers. Seed {seed}. Machine shared with other jobs (load average
{load0:.1f} -> {load1:.1f} on 2 cores): wall time is not a clean measurement, CPU time is closer.

| | this run | paper (real machine, §V-B) |
|---|---:|---:|
| base poses; how they ended | {r["poses"]}; {reasons} | |
| scoops | {r["scoops"]} | 380 |
| mean scoop volume (σ) | {r["scoop_volume_mean_m3"]:.2f} m³ ({r["scoop_volume_std_m3"]:.2f}) | 0.45 m³ (0.16) |
| refinement sweeps | {r["refinement_sweeps"]} | |
| mean cycle time | {r["cycle_time_mean_s"]:.1f} s | ≈ 32 s |
| estimated time | {r["estimated_time_s"] / 3600:.2f} h | 4 h 25 min |
| design cut / cut / fill | {r["design_cut_m3"]:.1f} / {r["volume_cut_m3"]:.1f} / {r["volume_filled_m3"]:.1f} m³ | |
| dig cells above target + 3 cm | {r["residual_above_tolerance_fraction"]:.2%} (goal ≤ 2 %) | |
| grade RMSE | {r["grade_rmse_m"] * 100:.1f} cm (goal ≤ 5 cm) | 7.2 cm |
| soil on no-go / boundary / no-dump / dig cells | {soil["no_go"]} / {soil["boundary"]} / {soil["no_dump"]} / {soil["dig"]} cells | |
| stands on a pile / on dug ground | {len(r["poses_on_pile"])} / {len(r["poses_on_dug_ground"])} | |
| re-handled (temporary and neutral soil dug again) | {r["rehandled_m3"]:.1f} m³ | |
| simulation wall / CPU time | {r["wall_s"]:.0f} s / {r["cpu_s"]:.0f} s (goal ≤ 60 s) | |

Results: `bench/results/excavation.json`.
"""
    return md


if __name__ == "__main__":
    raise SystemExit(main())
