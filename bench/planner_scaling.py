"""How the global planner's time and memory grow with the dig area: crop windows of increasing size.

    python -m bench.planner_scaling [--dataset exterior-crops] [--windows 63,52,73,...|all] [--tree LABEL=PATH ...] [--out FILE]
    python -m bench.planner_scaling --streets 70,140,280,560 [--tree LABEL=PATH ...]

Each window is planned in a fresh process (so its peak RSS is its own: the child
reports ``ru_maxrss``), with the full planner and the benchmark's scoring
(:func:`planning.bench.runner.run_site`), then by the zig-zag baseline (cheap; its
success and scores go beside the full planner's). ``--tree`` runs the same windows with the
code of other source trees as well (``before=/path/to/checkout``), interleaved window by
window, so two versions are compared in one run under the same load. Prints per
window the dig area, planning time (wall and the child's CPU time: on a shared
machine only the latter means much), seconds per 1,000 m², peak RSS, success and
coverage, and per tree the log-log slope of time over dig area; ``--windows all``
runs every window of the dataset, smallest first. Every finished window goes to a
journal (``--out`` with ``.journal.jsonl``) and the JSON and markdown section
(``bench/planner_scaling.md``: every ``planner_scaling*.json`` recorded) are rewritten
after each window, so a run stopped at any point has recorded what it finished and
a second run resumes (``--render``: only the markdown, from the JSON).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_WINDOWS = "63,42,69,52,73,46,91,82,66"  # Exterior Crops, 9.7k to 79k m² of dig area

# Runs in the child with only APIs every recent tree has, so older checkouts can be measured.
CHILD = r"""
import json, resource, sys, time
from bench.bench_planner import _windows_by_size
from planning.bench.datasets import build_sites
from planning.bench.runner import RunSpec, run_site
ds, wid = sys.argv[1], sys.argv[2]
fp, win = _windows_by_size(slice(None))
k = win.ids.index(wid)
win.ids, win.polygons = [win.ids[k]], [win.polygons[k]]
site = build_sites(ds, fp, win)[0]
t = time.process_time()
row = run_site(site, RunSpec())
row["cpu_s"] = time.process_time() - t
row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
row.pop("traceback", None)
zz = run_site(site, RunSpec("zigzag"))
row["zigzag"] = {k: zz.get(k) for k in ("success", "coverage", "coverage_strict", "S_p", "S_w_digbench", "plan_time_s")}
print("ROW " + json.dumps(row, default=float))
"""


# One θ evaluation (lanes and corner DP, the step the θ search repeats) on a synthetic
# street grid of side L m: 26 m blocks, 8 m streets, θ = 0.3 rad; CPU time, not wall.
CHILD_STREETS = r"""
import json, resource, sys, time
import shapely
from shapely.geometry import box
from planning.config import PlannerConfig
from planning.coverage.collision import Blocker
from planning.coverage.theta_plan import AreaContext, evaluate_theta
from sitemap.machine import MachineProfile
L = float(sys.argv[1])
blocks = [box(x + 4, y + 4, x + 30, y + 30) for x in range(0, int(L), 34) for y in range(0, int(L), 34)]
streets = box(0, 0, L, L).difference(shapely.union_all(blocks))
ctx = AreaContext(0, streets, MachineProfile(), PlannerConfig(), Blocker(shapely.union_all(blocks)), None)
t = time.process_time()
tp = evaluate_theta(ctx, 0.3)
cpu = time.process_time() - t
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print("ROW " + json.dumps({"L": L, "dig_area_m2": streets.area, "cells": len(tp.cells), "cpu_s": cpu, "J": tp.J, "peak_rss_mb": rss}))
"""


def run_streets(tree: Path, side: str, timeout_s: float) -> dict[str, Any]:
    """One θ evaluation of the street grid of side ``side`` m by the code in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", CHILD_STREETS, side], cwd=tree, env=env, capture_output=True, text=True, timeout=timeout_s)
    rows = [json.loads(line[4:]) for line in out.stdout.splitlines() if line.startswith("ROW ")]
    return rows[0] if rows else {"L": float(side), "error": f"exit {out.returncode}"}


def streets_markdown(doc: dict[str, Any]) -> list[str]:
    trees = list(doc["trees"])
    lines = [
        "",
        "### One θ evaluation on a street grid",
        "",
        f"`python -m bench.planner_scaling --streets {','.join(doc['sides'])}"
        + "".join(f" --tree {t}=PATH" for t in trees[1:])
        + "` — lanes and corner DP at one orientation (θ = 0.3 rad, the step the θ search repeats) on a synthetic street "
        "grid of side L (26 m blocks, 8 m streets); CPU time of the evaluation and the process's peak RSS, each in its own process; "
        f"{doc['when']}, {doc.get('cpu_count')} cores shared with other jobs. `this`: the code of this checkout; other trees: older "
        "checkouts run in the same session. The objective J is the same in every tree.",
        "",
        "| L [m] | dig area [m²] | cells | " + " | ".join(f"{t}: CPU [s] | peak RSS [MB]" for t in trees) + " |",
        "|---:|---:|---:|" + "---:|---:|" * len(trees),
    ]
    for k, side in enumerate(doc["sides"]):
        r0 = doc["trees"][trees[0]]["rows"][k]
        rs = [doc["trees"][t]["rows"][k] for t in trees]
        cells = " | ".join(f"{r.get('cpu_s', float('nan')):.1f} | {r.get('peak_rss_mb', float('nan')):.0f}" for r in rs)
        lines.append(f"| {side} | {r0.get('dig_area_m2', float('nan')):.0f} | {r0.get('cells', '')} | {cells} |")
    lines.append("")
    for t in trees:
        s = _slope([(r["dig_area_m2"], r["cpu_s"]) for r in doc["trees"][t]["rows"] if r.get("cpu_s")])
        lines.append(f"- {t}: CPU time ∝ A_d^{s:.2f} (log-log fit over the grids)." if s is not None else f"- {t}: too few grids for a fit.")
    return lines


def _slope(pts: list[tuple[float, float]]) -> float | None:
    import numpy as np

    if len(pts) < 2:
        return None
    a, t = np.log(np.array(pts)).T
    return float(np.polyfit(a, t, 1)[0])


def run_window(tree: Path, dataset: str, window: str, timeout_s: float) -> dict[str, Any]:
    """One window planned by the code in ``tree``, in its own process."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    try:
        out = subprocess.run([sys.executable, "-c", CHILD, dataset, window], cwd=tree, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"id": window, "error": f"timeout after {timeout_s:g} s", "wall_s": time.perf_counter() - t0}
    rows = [json.loads(line[4:]) for line in out.stdout.splitlines() if line.startswith("ROW ")]
    if not rows:
        return {"id": window, "error": f"exit {out.returncode}: {out.stderr.strip().splitlines()[-1:]}", "wall_s": time.perf_counter() - t0}
    rows[0]["wall_s"] = time.perf_counter() - t0
    return rows[0]


def slope(rows: list[dict[str, Any]]) -> float | None:
    """The least-squares slope of log(time) over log(dig area)."""
    import numpy as np

    key = "cpu_s" if rows and all(r.get("cpu_s") for r in rows if r.get("plan_time_s")) else "plan_time_s"
    pts = [(r["dig_area_m2"], r[key]) for r in rows if r.get(key) and r.get("dig_area_m2")]
    if len(pts) < 4:  # three windows under a varying load give no meaningful slope
        return None
    a, t = np.log(np.array(pts)).T
    return float(np.polyfit(a, t, 1)[0])


def markdown(doc: dict[str, Any]) -> str:
    """The BENCHMARKS subsection of a recorded run: one row per window, trees side by side,
    the zig-zag baseline (first tree) at the end."""
    trees = list(doc["trees"])
    by = {t: {r["id"]: r for r in doc["trees"][t]["rows"]} for t in trees}

    def cell(r: dict[str, Any] | None) -> str:
        if r is None:
            return "not run | | | | "
        if r.get("plan_time_s") is None:
            return f"{r.get('error') or 'failed'} | | | | "
        t, a, cpu = r["plan_time_s"], r["dig_area_m2"], r.get("cpu_s")
        ok = "yes" if r.get("success") else "no"
        cpus = f"{cpu:.1f} | {1000 * cpu / a:.2f}" if cpu else f"– | {1000 * t / a:.2f} (wall)"
        return f"{cpus} | {t:.1f} | {r.get('peak_rss_mb', float('nan')):.0f} | {ok}, {r.get('coverage', float('nan')):.3f}"

    def zz(r: dict[str, Any] | None) -> str:
        z = (r or {}).get("zigzag")
        if not z:
            return "– | – | –"
        nan = float("nan")
        ok = "yes" if z.get("success") else "no"
        return f"{ok}, {z.get('coverage') or nan:.3f} | {z.get('S_p') or nan:.2f} | {z.get('S_w_digbench') or nan:.2f}"

    head = " | ".join(f"{t}: CPU [s] | CPU s per 1,000 m² | wall [s] | peak RSS [MB] | success, coverage" for t in trees)
    done = [w for w in doc["windows"] if any(w in by[t] for t in trees)]
    total = doc.get("windows_total")
    scope = f"{len(done)} of the dataset's {total} windows, smallest first" if total else f"{len(done)} windows"
    if total and len(done) < total:
        scope += " (a subset: the run was stopped there)"
    cmd = f"python -m bench.planner_scaling --dataset {doc['dataset']} --windows {doc.get('windows_arg') or ','.join(doc['windows'])}"
    lines = [
        f"### {doc['dataset']}: {scope}",
        "",
        f"`{cmd}"
        + "".join(f" --tree {t}=PATH" for t in trees[1:])
        + f"` — {doc['when']}, {doc.get('cpu_count')} cores shared with other jobs"
        + (f" (load average {doc['load']})" if doc.get("load") else "")
        + f", {doc['wall_s'] / 60:.0f} min wall. Each window planned in its own process (full planner, default configuration; "
        "CPU time and peak RSS are that process's, the wall time swings with the load); `this` is the code of this checkout"
        + (", the other trees older checkouts run in the same session." if len(trees) > 1 else ".")
        + " Zig-zag: the baseline on the same window (success, paper coverage, S_p, S_w digbench form).",
        "",
        f"| window | dig area [m²] | {head} | zig-zag: success, coverage | S_p | S_w |",
        "|---|---:|" + "---:|---:|---:|---:|---|" * len(trees) + "---|---:|---:|",
    ]
    for w in done:
        a = next((by[t][w]["dig_area_m2"] for t in trees if w in by[t] and by[t][w].get("dig_area_m2")), float("nan"))
        lines.append(f"| {w} | {a:.0f} | " + " | ".join(cell(by[t].get(w)) for t in trees) + f" | {zz(by[trees[0]].get(w))} |")
    lines.append("")
    if doc.get("note"):
        lines += [doc["note"], ""]
    for t in trees:
        rs = [r for r in doc["trees"][t]["rows"] if r.get("plan_time_s") is not None]
        s = slope(rs)
        what = "CPU time" if rs and all(r.get("cpu_s") for r in rs) else "planning time"
        ok = sum(bool(r.get("success")) for r in rs)
        worst = max((r["peak_rss_mb"] for r in rs if r.get("peak_rss_mb")), default=None)
        facts = f"{ok} of {len(rs)} planned" + (f", peak RSS at most {worst:.0f} MB" if worst else "")
        fit = f"{what} ∝ A_d^{s:.2f} over these windows (log-log fit)" if s is not None else "too few windows for a fit"
        lines.append(f"- {t}: {facts}; {fit}.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.planner_scaling", description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="exterior-crops")
    ap.add_argument("--windows", default=DEFAULT_WINDOWS, help="comma-separated crop window ids")
    ap.add_argument("--tree", action="append", default=[], help="LABEL=PATH: also run the code of this source tree")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per window and tree [s]")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "planner_scaling.json")
    ap.add_argument("--md", type=Path, default=ROOT / "bench" / "planner_scaling.md", help="BENCHMARKS section (markdown)")
    ap.add_argument("--render", action="store_true", help="only rewrite the markdown section from --out (and --streets-out)")
    ap.add_argument("--streets", default=None, help="comma-separated sides [m] of synthetic street grids: one θ evaluation each, instead of windows")
    ap.add_argument("--streets-out", type=Path, default=ROOT / "bench" / "results" / "planner_scaling_streets.json")
    args = ap.parse_args(argv)
    from sitemap.io.atomic import write_text_atomic

    if args.render:
        write_text_atomic(args.md, _section(args.out, args.streets_out))
        return 0
    trees = [("this", ROOT)] + [(t.split("=", 1)[0], Path(t.split("=", 1)[1]).resolve()) for t in args.tree]
    if args.streets:
        t0 = time.perf_counter()
        sides = args.streets.split(",")
        srows: dict[str, list[dict[str, Any]]] = {label: [] for label, _ in trees}
        for side in sides:
            for label, tree in trees:
                srows[label].append(run_streets(tree, side, args.timeout))
                print(label, json.dumps(srows[label][-1]), flush=True)
        sdoc = {
            "benchmark": "planner_scaling_streets",
            "sides": sides,
            "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "cpu_count": os.cpu_count(),
            "wall_s": time.perf_counter() - t0,
            "trees": {label: {"rows": rs} for label, rs in srows.items()},
        }
        write_text_atomic(args.streets_out, json.dumps(sdoc, indent=1, default=float))
        write_text_atomic(args.md, _section(args.out, args.streets_out))
        return 0
    windows = _all_windows() if args.windows == "all" else args.windows.split(",")
    journal = args.out.with_suffix(".journal.jsonl")
    done = _read_journal(journal)
    rows: dict[str, list[dict[str, Any]]] = {label: [] for label, _ in trees}
    t0 = time.perf_counter()
    print(f"{'tree':>8} {'window':>6} {'A_d [m2]':>9} {'t [s]':>8} {'CPU [s]':>8} {'s/1000m2':>8} {'RSS [MB]':>8} {'ok':>3} {'coverage':>8}", flush=True)
    for w in windows:
        for label, tree in trees:
            r = done.get((label, w))
            if r is None:
                r = run_window(tree, args.dataset, w, args.timeout)
                with journal.open("a", encoding="utf-8") as f:  # one line a window: a kill loses at most the one running
                    f.write(json.dumps({"tree": label, "row": r}, default=float) + "\n")
            rows[label].append(r)
            a, t, cpu = r.get("dig_area_m2") or math.nan, r.get("plan_time_s") or math.nan, r.get("cpu_s") or math.nan
            print(
                f"{label:>8} {w:>6} {a:9.0f} {t:8.1f} {cpu:8.1f} {1000 * cpu / a:8.2f} {r.get('peak_rss_mb') or math.nan:8.0f} "
                f"{'yes' if r.get('success') else 'no':>3} {r.get('coverage') or math.nan:8.3f} {r.get('error') or ''}",
                flush=True,
            )
        doc = {
            "benchmark": "planner_scaling",
            "dataset": args.dataset,
            "windows": windows,
            "windows_arg": args.windows if args.windows == "all" else None,
            "windows_total": len(_all_windows()) if args.windows == "all" else None,
            "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "cpu_count": os.cpu_count(),
            "load": " / ".join(f"{x:.1f}" for x in os.getloadavg()),
            "wall_s": time.perf_counter() - t0,
            "trees": {label: {"slope": slope(rs), "rows": rs} for label, rs in rows.items()},
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(doc, indent=1, default=float))
        write_text_atomic(args.md, _section(args.out, args.streets_out))
    for label in rows:
        s = slope(rows[label])
        print(f"{label}: log-log slope of time over dig area {s:.2f}" if s is not None else f"{label}: too few windows for a slope")
    return 0


def _all_windows() -> list[str]:
    """Every crop window's id, smallest first (the order of :func:`bench.bench_planner._windows_by_size`)."""
    from planning.bench.datasets import read_footprints

    win = read_footprints(ROOT / "data" / "benchmarks" / "zurich_crops_dev.geojson")
    return [win.ids[i] for i in sorted(range(len(win.polygons)), key=lambda i: win.polygons[i].area)]


def _read_journal(path: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """(tree, window) -> the row of a window a run finished before (delete the journal when the planner changes)."""
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:  # a line cut by a kill
            continue
        out[(e["tree"], e["row"]["id"])] = e["row"]
    return out


def _section(windows: Path, streets: Path) -> str:
    """The markdown section from whichever records exist: ``windows`` and every other
    ``planner_scaling*.json`` window record beside it (by file name: two runs writing
    at once render the same section), then the street grids."""
    out = "## Global planner: time and memory over the dig area\n"
    others = sorted(p for p in windows.parent.glob("planner_scaling*.json") if p.resolve() != windows.resolve() and p.resolve() != streets.resolve())
    for p in sorted({windows, *others}):
        if p.exists():
            doc = json.loads(p.read_text(encoding="utf-8"))
            if doc.get("benchmark") == "planner_scaling":
                out += "\n" + markdown(doc)
    if streets.exists():
        out += "\n".join(streets_markdown(json.loads(streets.read_text(encoding="utf-8")))) + "\n"
    return out


if __name__ == "__main__":
    sys.exit(main())
