"""The θ search's cut (``theta_prune_rank``) against the exhaustive search: same plans? how much less work?

    python -m bench.theta_cut [--limit 8] [--crop-limit 2] [--ranks 1,3] [--datasets foundations,...]

The planner benchmark's default sites (the first ``--limit`` buildings of each
building dataset, the ``--crop-limit`` smallest crop windows), each planned with the
cut off (rank 0, the exhaustive search) and at each rank of ``--ranks``, one after
the other in one process. Per site: whether the plan's scores (poses, path, S_p,
S_w, both coverages, success) are the exhaustive search's exactly, the lanes runs
put through the footprint tests and the cells given candidate patterns (counted
around :func:`planning.coverage.corner_dp.evaluate_runs` and the cell step of
:func:`planning.coverage.theta_plan.evaluate_theta`: load-free measures of the work
the cut saves), and the CPU time. Writes ``bench/results/theta_cut.json`` and the
section ``bench/theta_cut.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCORES = ("n_poses", "path_length_m", "S_p", "S_w_digbench", "coverage", "coverage_strict", "success")


def _counting() -> dict[str, int]:
    """Count the θ search's work: wrap the two steps of a θ evaluation that cost (a benchmark's probe, not planner code)."""
    import planning.coverage.theta_plan as tp

    count = {"cells": 0, "runs": 0}
    cells, runs = tp._cell_candidates, tp.evaluate_runs

    def cell_candidates(*a: Any, **k: Any) -> Any:
        count["cells"] += 1
        return cells(*a, **k)

    def evaluate_runs(r: list, *a: Any, **k: Any) -> Any:
        count["runs"] += len(r)
        return runs(r, *a, **k)

    tp._cell_candidates, tp.evaluate_runs = cell_candidates, evaluate_runs
    return count


def measure(datasets: list[str], limit: int, crop_limit: int, ranks: list[int]) -> list[dict[str, Any]]:
    from bench.bench_planner import _sites
    from planning.bench.runner import RunSpec, run_site
    from planning.config import PlannerConfig

    count = _counting()
    rows = []
    for ds in datasets:
        for site in _sites(ds, limit, crop_limit, False)[0]:
            row: dict[str, Any] = {"dataset": ds, "id": site.id, "dig_area_m2": site.dig_area_m2}
            for r in [0, *ranks]:
                count.update(cells=0, runs=0)
                t = time.process_time()
                res = run_site(site, RunSpec(planner_config=PlannerConfig(theta_prune_rank=r)))
                row[f"rank{r}"] = {"cpu_s": time.process_time() - t, **count, **{k: res.get(k) for k in SCORES}}
            rows.append(row)
            print(json.dumps(row, default=float), flush=True)
    return rows


def markdown(doc: dict[str, Any]) -> str:
    ranks = doc["ranks"]
    lines = [
        "## Global planner: the θ search's cut",
        "",
        f"`python -m bench.theta_cut --limit {doc['limit']} --crop-limit {doc['crop_limit']} --ranks {','.join(map(str, ranks))}` — "
        f"{doc['when']}, {doc['cpu_count']} cores shared with other jobs (load average {doc['load']}). Each site planned by the exhaustive "
        "θ search (`theta_prune_rank=0`, the default) and with the cut at each rank; same plan: every score (poses, path, S_p, S_w, "
        "coverages, success) equal to the exhaustive search's; runs and cells: the lane runs put through the footprint tests and the "
        "cells given candidate patterns over the whole site (the θ search, the repair's re-plans), summed, relative to the exhaustive "
        "search; CPU: the same for the planning time (sum; swings with the load).",
        "",
        "| dataset | sites | " + " | ".join(f"rank {r}: same plan | runs | cells | CPU" for r in ranks) + " |",
        "|---|---:|" + "---:|---:|---:|---:|" * len(ranks),
    ]
    for ds in dict.fromkeys(r["dataset"] for r in doc["rows"]):
        rs = [r for r in doc["rows"] if r["dataset"] == ds]
        cells = []
        for k in ranks:
            same = sum(all(r[f"rank{k}"][s] == r["rank0"][s] for s in SCORES) for r in rs)
            ratio = {m: sum(r[f"rank{k}"][m] for r in rs) / max(sum(r["rank0"][m] for r in rs), 1e-9) for m in ("runs", "cells", "cpu_s")}
            cells.append(f"{same} of {len(rs)} | {ratio['runs']:.3f} | {ratio['cells']:.3f} | {ratio['cpu_s']:.2f}")
        lines.append(f"| {ds} | {len(rs)} | " + " | ".join(cells) + " |")
    lines += ["", doc["note"]] if doc.get("note") else []
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.theta_cut", description=__doc__.splitlines()[0])
    ap.add_argument("--limit", type=int, default=8, help="buildings per building dataset")
    ap.add_argument("--crop-limit", type=int, default=2, help="smallest crop windows per crop dataset")
    ap.add_argument("--ranks", default="1,3")
    ap.add_argument("--datasets", default="foundations,exterior,exterior-traversable,crops,exterior-crops")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "theta_cut.json")
    ap.add_argument("--md", type=Path, default=ROOT / "bench" / "theta_cut.md")
    ap.add_argument("--render", action="store_true", help="only rewrite the markdown from --out")
    args = ap.parse_args(argv)
    from sitemap.io.atomic import write_text_atomic

    if not args.render:
        ranks = [int(r) for r in args.ranks.split(",")]
        rows = measure(args.datasets.split(","), args.limit, args.crop_limit, ranks)
        doc = {
            "benchmark": "theta_cut",
            "limit": args.limit,
            "crop_limit": args.crop_limit,
            "ranks": ranks,
            "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "cpu_count": os.cpu_count(),
            "load": " / ".join(f"{x:.1f}" for x in os.getloadavg()),
            "rows": rows,
        }
        write_text_atomic(args.out, json.dumps(doc, indent=1, default=float) + "\n")
    write_text_atomic(args.md, markdown(json.loads(args.out.read_text(encoding="utf-8"))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
