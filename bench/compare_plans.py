"""Same plans before and after a change: dump the benchmark plans, compare two dumps.

    python -m bench.compare_plans dump OUT.jsonl [--set subset|foundations] [--workers N] [--milp-time-limit S]
    python -m bench.compare_plans compare BEFORE.jsonl AFTER.jsonl [--common] [--record JSON --note TEXT]

``dump`` plans the sites of the planner benchmark (``subset``: the default run of
``bench.bench_planner`` - the first 20 sites of each building dataset and the 2
smallest crop windows, with the full planner, θ = φ and the zig-zag baseline;
``foundations``: all 663 Foundations sites, full planner with and without orientation
optimisation) and writes one JSON line per plan: its base poses (x, y, yaw, area,
cell and lane ids, drive direction), warnings and the benchmark scores
(:func:`planning.bench.metrics.evaluate`). Lines come in completion order; with one
worker that is the sites' order, so two runs stopped early still share a prefix.
``compare`` checks that every plan of the first dump is in the second with the same
number of poses, the same ids, positions within 1 mm, yaws within 1e-6 rad and the
same scores (exit status 1 otherwise). Run the ``dump`` of the code before a change
from a copy of that code (``git worktree add`` or ``git archive``), since plans are
made lazily as the run goes. The planner is deterministic except for its MILP time
limit (``milp_time_limit_s``, 1 s): on a loaded machine HiGHS can stop early and a
spanning tree differ; ``--milp-time-limit 1000`` takes that out of a comparison.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

SPECS = {"subset": [("full", True), ("full", False), ("zigzag", False)], "foundations": [("full", True), ("full", False)]}


def _sites(which: str) -> list[Any]:
    from bench.bench_planner import DEFAULT_CROP_LIMIT
    from bench.bench_planner import _sites as bench_sites
    from planning.bench.datasets import DATASETS

    if which == "subset":
        return [s for ds in DATASETS for s in bench_sites(ds, 20, DEFAULT_CROP_LIMIT, False)[0]]
    return bench_sites("foundations", None, None, True)[0]


def plan_row(site: Any, planner: str, opt: bool, milp_time_limit_s: float | None = None) -> dict[str, Any]:
    """One site planned and scored, as a JSON-ready row."""
    import numpy as np

    from planning.bench.metrics import MetricsConfig, evaluate
    from planning.config import PlannerConfig
    from sitemap.machine import MachineProfile

    extra = {} if milp_time_limit_s is None else {"milp_time_limit_s": milp_time_limit_s}
    machine, cfg = MachineProfile(), PlannerConfig(optimize_orientation=opt, **extra)
    row: dict[str, Any] = {"dataset": site.dataset, "id": site.id, "planner": planner, "opt": opt}
    t0 = time.perf_counter()
    try:
        if planner == "full":
            from planning.coverage.planner import plan_areas

            plan = plan_areas(site.dig, machine, cfg, obstacles=site.obstacles, dump=None, no_drive=site.no_drive(), crs=site.crs)
        else:
            from planning.bench.zigzag import zigzag_plan

            plan = zigzag_plan(site, machine).plan
    except Exception as exc:  # noqa: BLE001 - a failure is a result to compare
        row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    row["t"] = time.perf_counter() - t0
    row["poses"] = [[p.x, p.y, p.yaw, p.area_id, p.cell_id, p.lane_id, str(p.drive_direction)] for p in plan.base_poses]
    row["warnings"] = list(plan.warnings)
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    row["scores"] = evaluate(site, poses, machine, MetricsConfig()).as_dict()
    return row


def dump(out: str, which: str, workers: int, milp_time_limit_s: float | None = None) -> None:
    jobs = [(s, p, o, milp_time_limit_s) for s in _sites(which) for p, o in SPECS[which]]
    print(f"{len(jobs)} plans", file=sys.stderr)
    with open(out, "w", encoding="utf-8") as f, ProcessPoolExecutor(workers) as ex:
        for fut in [ex.submit(plan_row, *j) for j in jobs]:  # in the sites' order
            f.write(json.dumps(fut.result()) + "\n")
            f.flush()


def _load(path: str) -> dict[tuple, dict[str, Any]]:
    with open(path, encoding="utf-8") as f:
        return {(r["dataset"], r["id"], r["planner"], r["opt"]): r for r in map(json.loads, f)}


def differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """What differs between two rows of the same plan (empty: the same plan)."""
    if a.get("error") != b.get("error"):
        return [f"error {a.get('error')!r} vs {b.get('error')!r}"]
    if "error" in a:
        return []
    pa, pb = a["poses"], b["poses"]
    if len(pa) != len(pb):
        return [f"{len(pa)} vs {len(pb)} poses"]
    out = []
    dxy = max((max(abs(p[0] - q[0]), abs(p[1] - q[1])) for p, q in zip(pa, pb)), default=0.0)
    dyaw = max((abs(math.remainder(p[2] - q[2], 2 * math.pi)) for p, q in zip(pa, pb)), default=0.0)
    if dxy > 1e-3:
        out.append(f"positions differ by up to {dxy:.4f} m")
    if dyaw > 1e-6:
        out.append(f"yaws differ by up to {dyaw:.2e} rad")
    if any(p[3:] != q[3:] for p, q in zip(pa, pb)):
        out.append("area/cell/lane ids or drive directions differ")
    diff = {k: (v, b["scores"].get(k)) for k, v in a["scores"].items() if v != b["scores"].get(k)}
    if diff:
        out.append(f"scores differ: {diff}")
    return out


def compare(before: str, after: str, common: bool = False, record: str | None = None, note: str = "") -> int:
    """Print what differs; ``common``: only the plans both dumps hold (runs stopped early).
    ``record``: also write the counts and differences as JSON (``bench/results/plan_identity.json``
    is shown in the planner's BENCHMARKS section), with ``note`` (trees, command, load)."""
    a, b = _load(before), _load(after)
    if common:
        a = {k: v for k, v in a.items() if k in b}
    bad: list[tuple[tuple, list[str]]] = []
    for k in a:
        d = ["missing"] if k not in b else differences(a[k], b[k])
        if d:
            bad.append((k, d))
            print(f"{k}: {'; '.join(d)}")
    same_bits = sum(1 for k in a if k in b and a[k].get("poses") == b[k].get("poses"))
    print(f"{len(a)} plans compared: {len(a) - len(bad)} the same (poses to 1 mm, scores equal; {same_bits} with bit-identical poses), {len(bad)} differ")
    if record:
        from pathlib import Path

        from sitemap.io.atomic import write_text_atomic

        doc = {
            "benchmark": "plan_identity",
            "note": note,
            "compared": len(a),
            "same": len(a) - len(bad),
            "bit_identical": same_bits,
            "differ": len(bad),
            "differences": [{"plan": list(k), "what": d} for k, d in bad],
            "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        }
        write_text_atomic(Path(record), json.dumps(doc, indent=1) + "\n")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.compare_plans", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out")
    d.add_argument("--set", choices=sorted(SPECS), default="subset")
    d.add_argument("--workers", type=int, default=1)
    d.add_argument("--milp-time-limit", type=float, default=None, help="the planner's milp_time_limit_s (default: the configuration's)")
    c = sub.add_parser("compare")
    c.add_argument("before")
    c.add_argument("after")
    c.add_argument("--common", action="store_true", help="compare only the plans both dumps hold")
    c.add_argument("--record", default=None, metavar="JSON", help="also write the counts here (bench/results/plan_identity.json: shown in bench/planner.md)")
    c.add_argument("--note", default="", help="with --record: the trees compared, the command and the load")
    args = ap.parse_args(argv)
    if args.cmd == "dump":
        dump(args.out, args.set, args.workers, args.milp_time_limit)
        return 0
    return compare(args.before, args.after, args.common, args.record, args.note)


if __name__ == "__main__":
    sys.exit(main())
