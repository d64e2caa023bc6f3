"""The failed legs of a recorded navigation benchmark, planned again with the RRT-Connect fallback.

Reads the ``failures`` of one dataset's run in a results file (``bench_planner --paths``),
rebuilds each leg exactly as the benchmark did (the site's base poses from the poses
cache or the planner, the ground dug before the leg, the leg's map) and runs the fallback
(:func:`planning.navigation.planner._connect`, ``connect_trials`` RRT-Connect runs on the
widest region) on it alone: which of the legs RRT* left unsolved a bidirectional search
drives, at what length and CPU time. Writes one JSON document.

    python -m bench.navigation_failures --results bench/results/navigation.json --dataset exterior \\
        --poses-cache /tmp/poses --out /tmp/exterior_failures.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any


def replan_failures(results: Path, dataset: str, poses_cache: str | None) -> dict[str, Any]:
    from bench.bench_planner import _sites
    from planning.bench.navigation import _plan, site_map
    from planning.bench.runner import RunSpec, _cached_poses
    from planning.config import PlannerConfig
    from planning.dig_order.plan import dug_before
    from planning.navigation import NavigationConfig
    from planning.navigation.planner import LegResult, _connect, _flush_note, _Setup, leg_bounds, seed_ompl
    from sitemap.machine import MachineProfile

    doc = json.loads(results.read_text(encoding="utf-8"))
    run = next(r for r in doc["runs"] if r["dataset"] == dataset and r.get("navigation"))
    sites = {s.id: s for s in _sites(dataset, None, None, True)[0]}
    machine, cfg = MachineProfile(), NavigationConfig()
    spec = RunSpec("full", machine, PlannerConfig(optimize_orientation=True), poses_cache=poses_cache)
    rows, have = [], {}
    for f in run["navigation"]["failures"]:
        site = sites[f["site"]]
        if site.id not in have:
            poses, _ = _cached_poses(site, spec)
            have = {site.id: (poses, _plan(site, poses, machine), site_map(site))}
        poses, plan, nav = have[site.id]
        i = int(f["from"])
        seed_ompl(cfg.seed)
        start, goal = tuple(poses[i]), tuple(poses[i + 1])
        leg_nav = nav.crop(leg_bounds(start, goal, machine, cfg)).with_dug(dug_before(plan, i + 1), cfg.dug_tolerance_m)
        setup = _Setup(leg_nav, machine, cfg, start, goal, cfg.region_margin_m)
        res, c0 = LegResult(solved=False), time.process_time()
        solved = _connect(res, setup, cfg)
        rs = float(setup.space.distance(setup.start, setup.goal))
        rows.append(
            {"site": site.id, "from": i, "solved": solved, "length_m": res.length_m, "reeds_shepp_m": rs, "cpu_s": time.process_time() - c0}
            | {"flush": bool(_flush_note(leg_nav, start, goal, machine)), "reason_before": f["reason"]}
        )
        print(json.dumps(rows[-1]), flush=True)
    return summarize(rows, results, dataset)


def summarize(rows: list[dict[str, Any]], results: Path, dataset: str) -> dict[str, Any]:
    """The document of the re-planned legs ``rows`` (also the JSON lines an interrupted run printed)."""
    from planning.navigation import NavigationConfig

    ok = [r for r in rows if r["solved"]]
    return {
        "results": str(results),
        "dataset": dataset,
        "navigation": NavigationConfig().model_dump(mode="json"),
        "legs": len(rows),
        "solved": len(ok),
        "flush_unsolved": sum(bool(r["flush"]) for r in rows if not r["solved"]),
        "length_over_reeds_shepp_median": statistics.median([r["length_m"] / r["reeds_shepp_m"] for r in ok]) if ok else None,
        "cpu_s": {"median": statistics.median([r["cpu_s"] for r in rows]) if rows else None, "total": sum(r["cpu_s"] for r in rows)},
        "per_leg": rows,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.navigation_failures", description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, required=True, help="a bench_planner --paths results file")
    ap.add_argument("--dataset", default="exterior")
    ap.add_argument("--poses-cache", default=None, help="the run's poses cache (else the sites are planned again)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--from-lines", type=Path, default=None, help="plan nothing: the document from the JSON lines a (stopped) run printed")
    args = ap.parse_args(argv)
    from sitemap.io.atomic import write_text_atomic

    if args.from_lines is not None:
        rows = [json.loads(line) for line in args.from_lines.read_text(encoding="utf-8").splitlines() if line.startswith("{")]
        doc = summarize(rows, args.results, args.dataset)
    else:
        doc = replan_failures(args.results, args.dataset, args.poses_cache)
    write_text_atomic(args.out, json.dumps(doc, indent=1) + "\n")
    print(f"{doc['solved']} of {doc['legs']} failed legs solved; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
