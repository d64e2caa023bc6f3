"""The planner benchmark's dataset runs: every dataset's sites planned in one dask cluster
(full planner, θ = φ, zig-zag), journalled, summarised and written out."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from typing import Any

from bench.planner_datasets import DEFAULT_CROP_LIMIT, PAPER, RESULTS, RUNS, TITLES, _n_windows, _sites, _skipped_dig_areas
from bench.planner_journal import _journal_writer, _read_journal
from bench.planner_paths import add_reference_ratios
from bench.planner_report import _num, render
from bench.planner_scores import add_ceilings, paired_ratios
from planning.bench.datasets import CROP_DATASETS


def run(args: argparse.Namespace, ap: argparse.ArgumentParser) -> int:
    """Plan and score the datasets ``args`` names; write the results JSON and the markdown section."""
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
    t_all = time.perf_counter()
    partial = False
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
        add_reference_ratios(summaries, site_lists, machine, args.paths_reference)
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
