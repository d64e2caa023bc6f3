"""Plan many sites: one site directory each under --out, and one summary (summary.csv, summary.json).

SITES is a YAML list (or a mapping with 'sites:') or a CSV with a header, one site a
row: name, and either survey + design (the whole pipeline, as `sitemap run`), or
site: an existing site directory with site.tif (plan only) or with terrain.tif and
a design (layers + plan); config: optional --config of that site. Relative paths
are relative to SITES.

Sites run in parallel with dask.distributed: on a LocalCluster of --workers
processes, or on the cluster of --scheduler tcp://HOST:PORT. Such workers get the
inputs by value and send the outputs back, unless --shared-dir names a directory
every worker sees at the same path (inputs and --out inside it). A site whose
worker dies is run once more, then reported as failed. Exit 0 when every site
planned, 1 when some failed (the summary says why), 2 for bad input.

Example: sitemap plan-batch sites.yaml --out out/batch --workers 2
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from pipelines.batch_job import make_job, plan_site_job, prune_failed, write_site_files
from pipelines.batch_sites import read_sites
from pipelines.common import ConfigOpt, QuietOpt, Ui, VerboseOpt, user_errors
from sitemap.errors import SitemapError

NO_ARGS_IS_HELP = True
COLUMNS = ("site", "success", "poses", "coverage", "S_p", "S_w", "time_s", "attempts", "error")


def summary_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else ("" if v is None else v)) for k, v in ((k, r.get(k)) for k in COLUMNS)})
    return buf.getvalue()


def _under(p: Path, root: Path) -> bool:
    try:
        p.resolve().relative_to(root.resolve())
        return True
    except ValueError:
        return False


@user_errors("plan-batch")
def command(
    sites_file: Annotated[Path, typer.Argument(metavar="SITES", help="YAML or CSV list of sites.", show_default=False)],
    out: Annotated[Path, typer.Option("--out", help="Directory for one site directory a site and the summary.", show_default=False)],
    workers: Annotated[Optional[int], typer.Option("--workers", "-j", min=1, help="Local worker processes \\[default: CPU count].", show_default=False)] = None,
    scheduler: Annotated[
        Optional[str], typer.Option("--scheduler", help="Address of a running dask.distributed scheduler (tcp://HOST:PORT).", show_default=False)
    ] = None,
    shared_dir: Annotated[
        Optional[Path],
        typer.Option(
            "--shared-dir", help="A directory all workers see at this path; inputs and --out in it are read and written in place.", show_default=False
        ),
    ] = None,
    config: ConfigOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    import contextlib
    import json
    import os
    import time

    from pipelines.site import write_report
    from sitemap.cluster import client_for, run_each, scheduler_retries
    from sitemap.io.atomic import write_text_atomic

    ui = Ui(quiet, verbose)
    entries = read_sites(sites_file)
    if config is not None:
        if not config.is_file():
            raise SitemapError("config not found", config)
        for e in entries:
            e.config = e.config or config
    if out.exists() and not out.is_dir():
        raise SitemapError("exists and is not a directory", out)
    names = {e.name for e in entries}
    if {"summary.csv", "summary.json"} & names:
        raise SitemapError("a site may not be named summary.csv or summary.json", sites_file)
    by_value = scheduler is not None and shared_dir is None
    if shared_dir is not None:
        if not shared_dir.is_dir():
            raise SitemapError("--shared-dir is not a directory", shared_dir)
        for e in entries:
            for p in (e.survey, e.design, e.site, e.config):
                if p is not None and not _under(p, shared_dir):
                    raise SitemapError(f"site '{e.name}': {p} is not under --shared-dir {shared_dir}", sites_file)
        if not _under(out, shared_dir):
            raise SitemapError(f"--out is not under --shared-dir {shared_dir}", out)
    out.mkdir(parents=True, exist_ok=True)
    n_workers = min(workers or os.cpu_count() or 1, len(entries))
    jobs = {e.name: make_job(e, out, by_value) for e in entries}
    by_name = {e.name: e for e in entries}
    where = scheduler or f"{n_workers} local worker process(es)"
    ui.info(f"{len(entries)} site(s) on {where}" + (" (inputs by value)" if by_value else ""))

    t0 = time.perf_counter()
    if scheduler is None and n_workers == 1:
        cluster = contextlib.nullcontext(None)  # one process: no cluster to start
    else:
        cluster = client_for(scheduler, n_workers)
    with cluster as client:
        if scheduler is not None:
            extra = scheduler_retries(client)
            if extra:
                ui.info(
                    f"[yellow]note:[/yellow] the scheduler re-runs a task on up to {extra} more worker(s) after a worker death before this "
                    "command's one retry (start it with DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=0 for one retry in all)"
                )
        with ui.progress() as prog:
            task = prog.add_task("sites", total=len(entries))

            def done(name: str, r: dict[str, Any]) -> None:
                files = r.pop("files", None)
                if files is not None:
                    write_site_files(out / name, files)
                elif not r.get("success"):
                    prune_failed(by_name[name], out / name)
                prog.advance(task)
                if r.get("success"):
                    msg = f"{name}: {r['poses']} base poses, coverage {r['coverage']:.3f}, S_p {r['S_p']:.2f}, S_w {r['S_w']:.2f} ({r['time_s']:.1f} s)"
                else:
                    msg = f"[red]{name}: failed[/red]: {r.get('error')}"
                ui.info(msg)  # one line a site, above a terminal's bar or between plain progress lines

            if client is None:
                results = {}
                for name, job in jobs.items():
                    results[name] = {**plan_site_job(job), "attempts": 1}
                    done(name, results[name])
            else:
                results = run_each(client, jobs, plan_site_job, on_done=done, prefix="plan-batch")
    wall = time.perf_counter() - t0
    rows = []
    for e in entries:  # the list's order; one row a site
        r = results[e.name]
        r.setdefault("site", e.name)
        rows.append({k: r.get(k) for k in (*COLUMNS, "plan_time_s", "worker")})
    ok = sum(bool(r["success"]) for r in rows)
    summary = {
        "sites": len(rows),
        "succeeded": ok,
        "failed": len(rows) - ok,
        "wall_time_s": wall,
        "scheduler": scheduler,
        "workers": None if scheduler else n_workers,
        "inputs": "by value" if by_value else "shared paths",
        "per_site": rows,
    }
    write_report(out / "summary.json", json.loads(json.dumps(summary, default=str)))
    write_text_atomic(out / "summary.csv", summary_csv(rows))
    ui.info(f"{ok} of {len(rows)} site(s) planned in {wall:.1f} s; summary: {out / 'summary.csv'}, {out / 'summary.json'}")
    if ok < len(rows):
        raise typer.Exit(1)
