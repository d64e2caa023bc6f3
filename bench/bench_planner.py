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
import json
from pathlib import Path
from typing import Any

from bench.planner_datasets import DATA, DEFAULT_CROP_LIMIT, PAPER, RESULTS, RUNS, SECTION, TITLES, _n_windows, _sites, _windows_by_size
from bench.planner_journal import _journal_writer, _read_journal
from bench.planner_report import markdown, render
from bench.planner_runs import run
from bench.planner_scores import add_ceilings, paired_ratios, time_scaling

# The names other code and the tests import from here (bench.compare_plans, bench.planner_scaling).
__all__ = [
    "DATA",
    "DEFAULT_CROP_LIMIT",
    "PAPER",
    "RESULTS",
    "RUNS",
    "SECTION",
    "TITLES",
    "_journal_writer",
    "_n_windows",
    "_read_journal",
    "_sites",
    "_windows_by_size",
    "add_ceilings",
    "main",
    "markdown",
    "paired_ratios",
    "render",
    "time_scaling",
]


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

    return run(args, ap)


if __name__ == "__main__":
    raise SystemExit(main())
