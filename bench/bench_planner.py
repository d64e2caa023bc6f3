"""The paper's planner benchmark (§V-A, Tables 2 and 3): full planner beside the zig-zag baseline.

Runs the five datasets from the shipped Zürich footprints (© OpenStreetMap
contributors, ODbL 1.0) with the full planner (with and without orientation
optimisation) and the fixed-axis zig-zag baseline, all in one dask cluster, and
prints the results with the full/zig-zag ratios. Writes ``bench/results/planner.json``
and the BENCHMARKS section ``bench/planner.md``.

Default: the first ``--limit`` (20) sites of each building dataset and the
``--crop-limit`` (2) smallest crop windows, a few minutes on 2 cores; ``--full``:
every site (663 buildings, 60 windows; hours), or with ``--crop-limit K`` every
building and the K smallest windows (the large Exterior Crops windows take hours each).

    python -m bench.bench_planner [--full] [--limit N] [--crop-limit K] [--workers N] [--datasets a,b] [--render]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from planning.bench.datasets import CROP_DATASETS

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "data" / "benchmarks"
RESULTS = REPO / "bench" / "results" / "planner.json"
SECTION = REPO / "bench" / "planner.md"

# Paper (Terenzi & Hutter, IEEE T-FR 2024) Table 3 coverage and Table 2 Foundations scores;
# the remaining table entries were not available to us (None).
PAPER = {
    "foundations": {"coverage": 0.982, "S_w": 19.89, "S_p": 5.08},
    "exterior": {"coverage": 0.972, "S_w": None, "S_p": None},
    "exterior-traversable": {"coverage": 0.978, "S_w": None, "S_p": None},
    "crops": {"coverage": 0.991, "S_w": None, "S_p": None},
    "exterior-crops": {"coverage": 0.982, "S_w": None, "S_p": None},
}
TITLES = {
    "foundations": "Foundations",
    "exterior": "Exterior Foundations",
    "exterior-traversable": "Exterior Foundations Traversable",
    "crops": "Crops",
    "exterior-crops": "Exterior Crops",
}
DEFAULT_CROP_LIMIT = 2  # crop windows of the default (subset) run
# Runs per dataset: (label, planner, orientation optimisation)
RUNS = [("full", "full", True), ("full, θ = φ", "full", False), ("zig-zag", "zigzag", False)]


def _sites(dataset: str, limit: int | None, crop_limit: int | None, full: bool):
    from planning.bench.datasets import build_sites, read_footprints

    if dataset in CROP_DATASETS:
        fp, win = _windows_by_size(slice(None, crop_limit))
        return build_sites(dataset, fp, win), (fp, win)
    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    return build_sites(dataset, fp, limit=None if full else limit), (fp,)


def _windows_by_size(part: slice):
    """(buildings, the crop windows sorted smallest first and sliced by ``part``).
    Smallest first: a 1 km crop holds a thousand buildings (minutes to hours a site),
    so an interrupted full run has done the small ones."""
    from planning.bench.datasets import read_footprints

    fp = read_footprints(DATA / "zurich_buildings_all.geojson")
    win = read_footprints(DATA / "zurich_crops_dev.geojson")
    order = sorted(range(len(win.polygons)), key=lambda i: win.polygons[i].area)[part]
    win.ids = [win.ids[i] for i in order]
    win.polygons = [win.polygons[i] for i in order]
    return fp, win


def _skipped_dig_areas(dataset: str, crop_limit: int) -> list[float]:
    """Dig areas of the crop windows a ``--crop-limit`` run leaves out (for the time estimate)."""
    from planning.bench.datasets import build_sites

    fp, win = _windows_by_size(slice(crop_limit, None))
    return [s.dig_area_m2 for s in build_sites(dataset, fp, win)] if win.ids else []


def time_scaling(rows: list[dict[str, Any]]) -> tuple[float, float] | None:
    """(b, c) of planning time t = c·A_d^b, a least-squares fit in log-log over the
    sites (at least 8 with positive times), or None."""
    import numpy as np

    pts = [(r["dig_area_m2"], r["plan_time_s"]) for r in rows if r.get("plan_time_s") and r.get("dig_area_m2") and r["plan_time_s"] > 0]
    if len(pts) < 8:
        return None
    a, t = np.log(np.array(pts)).T
    b, log_c = np.polyfit(a, t, 1)
    return float(b), float(np.exp(log_c))


def _scaling_lines(runs: list[dict[str, Any]]) -> list[str]:
    out = []
    for r in runs:
        if r["dataset"] not in CROP_DATASETS or r["planner"] != "full":
            continue
        fit = time_scaling(r["per_site"])
        if fit is None:
            continue
        b, c = fit
        line = f"{TITLES[r['dataset']]} {_label(r)}: planning time ∝ A_d^{b:.2f} over its {r['sites']} windows (log-log fit)"
        skipped = r.get("skipped_dig_area_m2") or []
        if skipped:
            hours = sum(c * a**b for a in skipped) / 3600
            line += (
                f"; the {len(skipped)} larger windows not run ({sum(skipped) / 1e6:.1f} M m² dug, up to "
                f"{max(skipped) / 1e3:.0f} k m²) would take about {hours:.0f} CPU-hours by that fit"
            )
        out.append(line + ".")
    return out


CEILING_BELOW = 0.99  # sites whose coverage is below this get their coverage ceiling


def add_ceilings(summaries: list[dict[str, Any]], sites_of: Callable[[str], list[Any]], machine: Any) -> None:
    """For every site the full planner covers less than ``CEILING_BELOW`` of, the most
    any planner could (:func:`planning.bench.metrics.coverage_ceiling`), into the
    full run's summary as ``coverage_ceiling`` {site id: fraction}."""
    from planning.bench.metrics import coverage_ceiling

    for s in summaries:
        if s["planner"] != "full" or not s["orientation_optimization"]:
            continue
        low = {r["id"] for r in s["per_site"] if r.get("coverage") is not None and r["coverage"] < CEILING_BELOW}
        have = s.get("coverage_ceiling") or {}
        todo = low - set(have)
        if todo:
            for site in sites_of(s["dataset"]):
                if site.id in todo:
                    have[site.id] = coverage_ceiling(site, machine)
        if have:
            s["coverage_ceiling"] = have


def _ceiling_lines(runs: list[dict[str, Any]]) -> list[str]:
    out = []
    for r in runs:
        ceil = r.get("coverage_ceiling")
        if not ceil:
            continue
        rows = {x["id"]: x for x in r["per_site"]}
        got = [rows[k]["coverage"] for k in ceil if k in rows and rows[k].get("coverage") is not None]
        top = [ceil[k] for k in ceil if k in rows and rows[k].get("coverage") is not None]
        if not got:
            continue
        out.append(
            f"{TITLES[r['dataset']]} {_label(r)}: {len(got)} site(s) below {CEILING_BELOW:g} coverage; there the coverage is "
            f"{sum(got) / len(got):.3f} (mean) of a ceiling of {sum(top) / len(top):.3f} - the dig cells within R_max of any "
            "stand clear of obstacles and on the map (safety margin included); the rest no planner reaches "
            "(passages narrower than the machine)."
        )
    return out


def _n_windows() -> int:
    from planning.bench.datasets import read_footprints

    return len(read_footprints(DATA / "zurich_crops_dev.geojson").ids)


def _ratio(a: Any, b: Any) -> float | None:
    if a is None or b is None or not b:
        return None
    return float(a) / float(b)


def paired_ratios(summaries: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Full planner ÷ zig-zag per dataset, paired: means over the sites both planners
    planned (failed or not), so a baseline that succeeds only on the small sites is
    not compared on those alone; the time ratio is of the medians over all sites."""
    out: dict[str, dict[str, Any]] = {}
    for full in summaries:
        if full["planner"] != "full" or not full["orientation_optimization"]:
            continue
        ds = full["dataset"]
        zz = next((s for s in summaries if s["dataset"] == ds and s["planner"] == "zigzag"), None)
        if zz is None:
            continue
        # A row has scores when the planner returned poses (a failed check still scores).
        a = {r["id"]: r for r in full["per_site"] if r.get("S_p") is not None}
        b = {r["id"]: r for r in zz["per_site"] if r.get("S_p") is not None}
        both = [k for k in a if k in b]
        r: dict[str, Any] = {"paired_sites": len(both)}
        for key in ("S_p", "S_w", "coverage", "coverage_strict"):
            pairs = [(a[k][key], b[k][key]) for k in both if a[k].get(key) is not None and b[k].get(key) is not None]
            r[key] = _ratio(sum(x for x, _ in pairs), sum(y for _, y in pairs)) if pairs else None
        r["plan_time_s"] = _ratio(full["plan_time_s"]["median"], zz["plan_time_s"]["median"])
        out[ds] = r
    return out


def _ratio_lines(summaries: list[dict[str, Any]], brief: bool = False) -> list[str]:
    ratios = paired_ratios(summaries)
    if not ratios:
        return []
    lines = [
        "Full planner ÷ zig-zag, paired (as above):"
        if brief
        else "Full planner ÷ zig-zag, paired: means over the sites both planned, success or not (below 1 is better for "
        "S_p, S_w and time, above 1 for coverage; time: ratio of the medians):",
        "",
        "| dataset | paired sites | S_p | S_w | coverage | strict coverage | median time |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for ds, r in ratios.items():
        lines.append(
            f"| {TITLES[ds]} | {r['paired_sites']} | {_num(r['S_p'])} | {_num(r['S_w'])} | {_num(r['coverage'], 3)} | "
            f"{_num(r['coverage_strict'], 3)} | {_num(r['plan_time_s'], 1)} |"
        )
    return lines


def _m(d: dict[str, Any] | None) -> float | None:
    return None if d is None else d.get("mean")


def _fmt(d: dict[str, Any], digits: int = 2) -> str:
    if d.get("mean") is None:
        return "–"
    return f"{d['mean']:.{digits}f} ({d['std']:.{digits}f})"


def _num(v: float | None, digits: int = 2) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _label(s: dict[str, Any]) -> str:
    if s["planner"] != "full":
        return "zig-zag"
    return "full" if s["orientation_optimization"] else "full, θ = φ"


def goals(summaries: list[dict[str, Any]]) -> list[tuple[str, bool | None, str]]:
    """The issue's goals, checked against the full planner (with orientation optimisation)."""
    full = {s["dataset"]: s for s in summaries if s["planner"] == "full" and s["orientation_optimization"]}
    out: list[tuple[str, bool | None, str]] = []
    for ds, s in full.items():
        out.append((f"{TITLES[ds]}: 100 % success", s["success_rate"] == 1.0, f"{100 * (s['success_rate'] or 0):.1f} %"))
        cov = _m(s["coverage"])
        out.append((f"{TITLES[ds]}: coverage ≥ 0.99", None if cov is None else cov >= 0.99, _num(cov, 3)))
    f = full.get("foundations")
    if f is not None:
        strict, sw, sp, t = _m(f["coverage_strict"]), _m(f["S_w_digbench"]), _m(f["S_p"]), f["plan_time_s"]["median"]
        out.append(("Foundations: strict coverage ≥ 0.99", None if strict is None else strict >= 0.99, _num(strict, 3)))
        out.append(("Foundations: S_w (digbench form) ≤ 16", None if sw is None else sw <= 16, _num(sw)))
        out.append(("Foundations: S_p ≤ 4.0", None if sp is None else sp <= 4.0, _num(sp)))
        out.append(("Foundations: median planning time ≤ 2 s", None if t is None else t <= 2.0, _num(t)))
    return out


def _run_line(meta: dict[str, Any]) -> str:
    datasets = meta.get("datasets") or list(PAPER)
    runs = meta.get("runs") or []
    no_phi = bool(runs) and not any(r["planner"] == "full" and not r["orientation_optimization"] for r in runs)
    cmd = (
        "python -m bench.bench_planner"
        + (" --full" if meta["full"] else "")
        + (" --no-fixed-axis" if no_phi else "")
        + (f" --crop-limit {meta['crop_limit']}" if meta["full"] and meta.get("crop_limit") else "")
        + ("" if list(datasets) == list(PAPER) else f" --datasets {','.join(datasets)}")
    )
    resumed = [f"{TITLES[r['dataset']]} {_label(r)} {r['resumed_sites']}" for r in runs if r.get("resumed_sites")]
    if resumed:
        scope_note = " Resumed from the journal of an interrupted run (sites done before; the wall times cover the rest): " + ", ".join(resumed) + "."
    else:
        scope_note = ""
    if meta["full"] and meta.get("crop_limit"):
        scope = f"Every building site; the {meta['crop_limit']} smallest of the {meta.get('crop_windows_total', '?')} crop windows."
    else:
        scope = (
            "Every site."
            if meta["full"]
            else f"Subset: the first {meta['limit']} buildings of each building dataset, the {meta['crop_limit']} smallest crop windows (`--full` for all)."
        )
    workers = f"{meta['workers']} single-threaded dask worker{'s' if meta['workers'] != 1 else ''}"
    return f"`{cmd}` — {meta['when']}, {meta['machine_info']}, {workers}, {meta['wall_s']:.0f} s wall. {scope}{scope_note}"


def _table_lines(summaries: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| dataset | planner | sites | success | S_p | S_w | S_w (digbench) | coverage | strict coverage "
        "| time median / max [s] | paper S_p | paper S_w | paper coverage |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in summaries:
        p = PAPER[s["dataset"]]
        label = _label(s)
        first = s["planner"] == "full" and s["orientation_optimization"]
        t = s["plan_time_s"]
        succ = "–" if s["success_rate"] is None else f"{100 * s['success_rate']:.1f} %"
        lines.append(
            f"| {TITLES[s['dataset']] if first else ''} | {label} | {s['sites']} | {succ} | "
            f"{_fmt(s['S_p'])} | {_fmt(s['S_w'])} | {_fmt(s['S_w_digbench'])} | {_fmt(s['coverage'], 3)} | {_fmt(s['coverage_strict'], 3)} | "
            f"{_num(t['median'])} / {_num(t['max'])} | " + (f"{_num(p['S_p'])} | {_num(p['S_w'])} | {_num(p['coverage'], 3)} |" if first else " | | |")
        )
    return lines


def _walls(summaries: list[dict[str, Any]]) -> str:
    """Wall time of each run over all its sites (the 'whole set on 2 cores' goal)."""
    parts = []
    for s in summaries:
        if s.get("wall_s") is None:
            continue
        part = f"{TITLES[s['dataset']]} {_label(s)} {s['wall_s']:.0f} s"
        total = (s.get("plan_time_s") or {}).get("total")
        if s.get("resumed_sites") and total:
            part += f" (resumed; its sites' planning times sum to {total / 3600:.1f} CPU-h)"
        parts.append(part)
    return "Wall time per run (all its sites, all workers): " + "; ".join(parts) + "." if parts else ""


def _largest_records(docs: list[dict[str, Any]]) -> list[tuple[dict[str, Any], list[dict[str, Any]]]]:
    """Per dataset (paper order), the recorded document whose full-planner run has the
    most sites, with that document's runs of the dataset."""
    out = []
    for ds in PAPER:
        best = None
        for doc in docs:
            full = [r for r in doc["runs"] if r["dataset"] == ds and r["planner"] == "full" and r["orientation_optimization"]]
            if full and (best is None or full[0]["sites"] > best[0]):
                best = (full[0]["sites"], doc)
        if best is not None:
            out.append((best[1], [r for r in best[1]["runs"] if r["dataset"] == ds]))
    return out


def _headline_lines(docs: list[dict[str, Any]]) -> list[str]:
    """The largest record of each dataset in one table, and the goals checked on it."""
    recs = _largest_records(docs)
    if not recs:
        return []
    lines = [
        "Largest record of each dataset, full planner with orientation optimisation (mean over successful sites; the records themselves follow below):",
        "",
        "| dataset | sites | success | coverage | strict coverage | S_p | S_w (digbench) | time median / max [s] | zig-zag success | paper coverage | record |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    runs: list[dict[str, Any]] = []
    for doc, rs in recs:
        runs += rs
        f = next(r for r in rs if r["planner"] == "full" and r["orientation_optimization"])
        z = next((r for r in rs if r["planner"] == "zigzag"), None)
        t = f["plan_time_s"]
        zs = "–" if z is None or z["success_rate"] is None else f"{100 * z['success_rate']:.1f} %"
        n = f"{f['sites']}" if doc.get("full") and not doc.get("crop_limit") else f"{f['sites']} (subset)"
        lines.append(
            f"| {TITLES[f['dataset']]} | {n} | {100 * (f['success_rate'] or 0):.1f} % | {_num(_m(f['coverage']), 3)} | "
            f"{_num(_m(f['coverage_strict']), 3)} | {_num(_m(f['S_p']))} | {_num(_m(f['S_w_digbench']))} | {_num(t['median'])} / {_num(t['max'])} | "
            f"{zs} | {_num(PAPER[f['dataset']]['coverage'], 3)} | `{doc.get('file', '')}` |"
        )
    lines += ["", "Goals (issue 5) on these records:", ""]
    for name, ok, val in goals(runs):
        mark = "n/a" if ok is None else ("✓" if ok else "✗")
        lines.append(f"- {mark} {name} — {val}")
    return lines


def markdown(summaries: list[dict[str, Any]], meta: dict[str, Any], others: list[dict[str, Any]] | None = None) -> str:
    """The BENCHMARKS.md section: the five-dataset table beside the paper's values.

    ``others``: earlier recorded runs (results JSON documents) shown after this one.
    """
    lines = [
        "## Global planner: the paper's five datasets (Tables 2 and 3)",
        "",
        *_headline_lines([{**meta, "runs": summaries}, *(others or [])]),
        "",
        "### Default run (`make bench`)",
        "",
        _run_line(meta),
        "",
        "Success: the planner returned base poses and every pose's footprint is collision-free, on the map and never on "
        "dug ground. S_p = L_p/√A_d (eq. 10); S_w = N_w·A_w/A_d with A_w = ½πR_max² (eq. 11) and, in the digbench form "
        "the paper's tables compare with, A_w = π²/2·R_max²; coverage = dig cells within R_max of a base pose (the paper's); "
        "strict = dig cells inside some pose's front or front-side dig zone. Mean (std) over successful sites; planning "
        "time (one core) median / max over all sites. Definitions and dataset construction: docs/plan_files.md.",
        "",
        *_table_lines(summaries),
        "",
        _walls(summaries),
    ]
    notes = _ceiling_lines(summaries) + _scaling_lines(summaries)
    if notes:
        lines += ["", *[f"- {n}" for n in notes]]
    lines += ["", *_ratio_lines(summaries)]
    lines += ["", "Goals (issue 5), full planner with orientation optimisation:", ""]
    for name, ok, val in goals(summaries):
        mark = "n/a" if ok is None else ("✓" if ok else "✗")
        lines.append(f"- {mark} {name} — {val}")
    fails = [(s["dataset"], _label(s), r) for s in summaries for r in s["per_site"] if not r.get("success")]
    if fails:
        lines += ["", "Failures (first five per run):", ""]
        seen: dict[tuple[str, str], int] = {}
        for ds, pl, r in fails:
            k = (ds, pl)
            seen[k] = seen.get(k, 0) + 1
            if seen[k] <= 5:
                lines.append(f"- {TITLES[ds]}, {pl}, site `{r['id']}`: {(r.get('error') or '').splitlines()[0][:240]}")
    for doc in others or []:
        lines += ["", f"### Also recorded: `{doc['file']}`", "", _run_line(doc), "", *_table_lines(doc["runs"]), "", _walls(doc["runs"])]
        notes = _ceiling_lines(doc["runs"]) + _scaling_lines(doc["runs"])
        if notes:
            lines += ["", *[f"- {n}" for n in notes]]
        lines += ["", *_ratio_lines(doc["runs"], brief=True)]
        missed = [f"- ✗ {name} — {val}" for name, ok, val in goals(doc["runs"]) if ok is False]
        if missed:
            lines += ["", "Goals missed there:", "", *missed]
    lines += [
        "",
        "Paper values: Table 3 coverage for all five datasets and Table 2 S_w, S_p for Foundations; the other Table 2 "
        "entries were not available to us. The zig-zag baseline lays lanes along each area's main axis, ignores "
        "obstacles for the layout and drops (counts) poses that collide or leave the map.",
        "",
        f"Data: {meta['attribution']}.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_planner", description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="every site of every dataset (hours)")
    ap.add_argument("--limit", type=int, default=20, help="sites per building dataset (default 20)")
    ap.add_argument("--crop-limit", type=int, default=None, help="smallest crop windows per crop dataset (default 2; with --full: all 60 unless given)")
    ap.add_argument("--workers", type=int, default=2, help="dask worker processes (default 2)")
    ap.add_argument("--datasets", default=",".join(PAPER), help="comma-separated subset of the five datasets")
    ap.add_argument(
        "--out", type=Path, default=None, help="results JSON (default bench/results/planner.json for the default run, planner_full[_DATASETS].json otherwise)"
    )
    ap.add_argument("--md", type=Path, default=SECTION, help="BENCHMARKS section (markdown)")
    ap.add_argument("--no-fixed-axis", action="store_true", help="skip the θ = φ ablation (full runs: it adds about a third)")
    ap.add_argument(
        "--journal",
        type=Path,
        default=None,
        help="append each finished site here (JSON lines) and skip the sites already in it: a long run resumes where it stopped "
        "(default for --full: the results file with .journal.jsonl; delete it when the planner changes)",
    )
    ap.add_argument(
        "--ceilings",
        type=Path,
        nargs="*",
        default=None,
        metavar="RESULTS",
        help="only add the coverage ceilings of the low-coverage sites to these recorded results (no planning), then render",
    )
    ap.add_argument("--render", action="store_true", help="only rewrite the markdown section from the recorded results")
    ap.add_argument("--paths", action="store_true", help="also plan and re-check every leg between the full planner's poses (the results gain `navigation`)")
    ap.add_argument("--paths-only", action="store_true", help="with --paths: only the full planner (no θ = φ, no zig-zag)")
    ap.add_argument(
        "--paths-reference", type=int, default=0, metavar="K", help="with --paths: re-plan K RRT* legs with one 20 s run each and record the length ratios"
    )
    ap.add_argument(
        "--assemble",
        action="store_true",
        help="plan nothing: write the results and markdown from the sites in the journal (an interrupted --full run; the journal stays: a later run resumes)",
    )
    ap.add_argument(
        "--poses-cache", type=Path, default=None, metavar="DIR", help="keep the full planner's base poses here; later runs reuse them (navigation re-runs)"
    )
    args = ap.parse_args(argv)
    if args.ceilings is not None:
        from planning.io.plan_json import json_safe
        from sitemap.io.atomic import write_text_atomic
        from sitemap.machine import MachineProfile

        for f in args.ceilings:
            doc = json.loads(f.read_text(encoding="utf-8"))
            cache: dict[str, list[Any]] = {}

            def sites_of(ds: str, doc: dict[str, Any] = doc, cache: dict[str, list[Any]] = cache) -> list[Any]:
                if ds not in cache:
                    cache[ds] = _sites(ds, doc.get("limit"), doc.get("crop_limit"), bool(doc.get("full")))[0]
                return cache[ds]

            add_ceilings(doc["runs"], sites_of, MachineProfile())
            write_text_atomic(f, json.dumps(json_safe(doc), indent=1, allow_nan=False) + "\n")
            print(f"added the coverage ceilings to {f}")
        render(args.md)
        return 0
    if args.render:
        render(args.md)
        print(f"wrote {args.md}")
        return 0

    from rich.console import Console

    from planning.bench.datasets import attribution
    from planning.bench.runner import RunSpec, local_cluster, results_table, run_sites, summarize
    from planning.config import PlannerConfig
    from planning.io.plan_json import json_safe
    from sitemap.io.atomic import write_text_atomic
    from sitemap.machine import MachineProfile

    console = Console(width=None if sys.stdout.isatty() else 160)
    datasets = [d.strip() for d in args.datasets.split(",") if d.strip()]
    unknown = [d for d in datasets if d not in PAPER]
    if unknown:
        ap.error(f"unknown dataset(s): {', '.join(unknown)}")
    if args.out is None:
        if not args.full and datasets == list(PAPER):
            args.out = RESULTS
        else:
            tag = ("full" if args.full else "subset") + ("" if datasets == list(PAPER) else "_" + "+".join(datasets))
            args.out = RESULTS.with_name(f"planner_{tag}.json")
    if args.crop_limit is None and not args.full:
        args.crop_limit = DEFAULT_CROP_LIMIT
    machine = MachineProfile()
    journal = args.journal if args.journal is not None else (args.out.with_suffix(".journal.jsonl") if args.full else None)
    done = _read_journal(journal)
    summaries: list[dict[str, Any]] = []
    notes: list[str | None] = []
    site_lists: dict[str, list[Any]] = {}
    partial = False
    t_all = time.perf_counter()
    with contextlib.nullcontext() if args.assemble else local_cluster(args.workers) as client:
        for ds in datasets:
            sites, sources = _sites(ds, args.limit, args.crop_limit, args.full)
            site_lists[ds] = sites
            notes.append(attribution(*sources))
            for label, planner, opt in RUNS:
                if args.no_fixed_axis and planner == "full" and not opt:
                    continue
                if args.paths_only and not (planner == "full" and opt):
                    continue
                spec = RunSpec(
                    planner, machine, PlannerConfig(optimize_orientation=opt) if planner == "full" else None, paths=args.paths and planner == "full" and opt
                )
                if args.poses_cache is not None and planner == "full" and opt:
                    spec.poses_cache = str(args.poses_cache)
                t0 = time.perf_counter()
                have = done.get((ds, label), {})
                todo = [] if args.assemble else [x for x in sites if x.id not in have]
                new = run_sites(todo, spec, client=client, on_done=_journal_writer(journal, ds, label)) if todo else []
                by_id = {**have, **{r["id"]: r for r in new}}
                res = [by_id[x.id] for x in sites if x.id in by_id]
                s = summarize(res, ds, spec, notes[-1])
                s["wall_s"] = time.perf_counter() - t0
                if args.full and args.crop_limit and ds in CROP_DATASETS and planner == "full":
                    s["skipped_dig_area_m2"] = _skipped_dig_areas(ds, args.crop_limit)
                resumed = sum(x.id in have for x in sites)
                if resumed:
                    s["resumed_sites"] = resumed  # from the journal: wall_s covers the rest only
                if len(res) < len(sites):  # --assemble of an unfinished run: say which sites
                    partial = True
                    s["sites_total"], s["site_ids"] = len(sites), [r["id"] for r in res]
                summaries.append(s)
                console.print(f"{TITLES[ds]:<34} {label:<12} {len(sites):>4} sites  success {100 * (s['success_rate'] or 0):5.1f} %  {s['wall_s']:6.1f} s wall")
    wall = time.perf_counter() - t_all
    if args.paths and args.paths_reference:
        from planning.bench.navigation import reference_ratios
        from planning.bench.runner import RunSpec, plan_site_poses

        def poses_of(site: Any) -> Any:  # a BenchSite -> its full-planner base poses
            return plan_site_poses(site, RunSpec("full", machine))[0]

        for s in summaries:
            if s.get("navigation"):
                s["navigation"]["reference_20s"] = reference_ratios(s, site_lists[s["dataset"]], machine, args.paths_reference, poses_of)
    add_ceilings(summaries, site_lists.__getitem__, machine)

    ratios = paired_ratios(summaries)
    console.print(results_table(summaries, title="Global planner benchmark (mean (std) over successful sites)"))
    from rich.table import Table

    rt = Table(title="full planner ÷ zig-zag")
    for c in ("dataset", "paired", "S_p", "S_w", "coverage", "strict", "median time"):
        rt.add_column(c, justify="left" if c == "dataset" else "right")
    for ds, r in ratios.items():
        rt.add_row(ds, str(r["paired_sites"]), _num(r["S_p"]), _num(r["S_w"]), _num(r["coverage"], 3), _num(r["coverage_strict"], 3), _num(r["plan_time_s"], 1))
    console.print(rt)
    note = "; ".join(dict.fromkeys(n for n in notes if n)) or "Building footprints © OpenStreetMap contributors, ODbL 1.0"
    console.print(f"[dim]{note}[/dim]")

    meta = {
        "full": args.full,
        "limit": args.limit,
        "crop_limit": args.crop_limit,
        "crop_windows_total": _n_windows(),
        "workers": args.workers,
        "wall_s": wall,
        "when": datetime.now(UTC).strftime("%Y-%m-%d"),
        "machine_info": f"{platform.machine()}, {os.cpu_count()} cores",
        "ratios": ratios,
        "attribution": note,
        "datasets": datasets,
        "partial": partial,
    }
    doc = {"benchmark": "planner", **{k: v for k, v in meta.items()}, "machine_profile": machine.model_dump(mode="json"), "paper": PAPER, "runs": summaries}
    write_text_atomic(args.out, json.dumps(json_safe(doc), indent=1, allow_nan=False) + "\n")
    if journal is not None and journal.exists() and not partial and not (args.full and args.crop_limit):
        # Every site is in the results now; a stale journal would skip them next time.
        # A run limited to the smallest windows keeps it: a larger --crop-limit resumes.
        journal.unlink()
    render(args.md, primary=args.out)
    console.print(f"wrote {args.out} and {args.md}")
    return 0


def _read_journal(path: Path | None) -> dict[tuple[str, str], dict[str, dict[str, Any]]]:
    """(dataset, run label) -> site id -> result row, from a journal of finished sites.

    A site whose worker process died (``worker error``: killed for memory, say) is not
    a result of the planner: it is left out, so a resumed run plans it again."""
    out: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    if path is None or not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut off when the run was killed
        row = rec["row"]
        if str(row.get("error") or "").startswith("worker error"):
            continue
        out.setdefault((rec["dataset"], rec["run"]), {})[row["id"]] = row
    return out


def _journal_writer(path: Path | None, dataset: str, label: str):
    """A callback appending each finished site to the journal (flushed: a kill loses at most one line)."""
    if path is None:
        return None
    from planning.io.plan_json import json_safe

    path.parent.mkdir(parents=True, exist_ok=True)

    def write(row: dict[str, Any]) -> None:
        with path.open("ab+") as f:
            f.seek(0, os.SEEK_END)
            if f.tell():
                f.seek(-1, os.SEEK_END)
                cut = f.read(1) != b"\n"  # a line cut off by a kill: start a fresh one
            else:
                cut = False
            text = ("\n" if cut else "") + json.dumps(json_safe({"dataset": dataset, "run": label, "row": row}), allow_nan=False) + "\n"
            f.write(text.encode())

    return write


def render(md: Path = SECTION, primary: Path | None = None) -> None:
    """Write the BENCHMARKS section from every recorded ``planner*.json`` beside
    ``primary`` (default ``bench/results/``): the default five-dataset run
    (``planner.json``) first, else ``primary``, the others below it."""
    from sitemap.io.atomic import write_text_atomic

    folder = Path(primary).parent if primary is not None else RESULTS.parent
    default = folder / RESULTS.name
    docs = []
    for f in sorted(folder.glob("planner*.json")):
        try:
            doc = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        if doc.get("benchmark") == "planner" and doc.get("runs"):
            doc["file"] = f"bench/results/{f.name}"
            docs.append((f, doc))
    if not docs:
        return
    first = default if default.exists() else (primary or docs[0][0])
    main_doc = next((d for f, d in docs if f.resolve() == Path(first).resolve()), docs[0][1])
    others = [d for _, d in docs if d is not main_doc]
    write_text_atomic(md, markdown(main_doc["runs"], main_doc, others))


if __name__ == "__main__":
    raise SystemExit(main())
