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
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from pipelines.common import ConfigOpt, QuietOpt, Ui, VerboseOpt, user_errors
from sitemap.errors import SitemapError

NO_ARGS_IS_HELP = True
COLUMNS = ("site", "success", "poses", "coverage", "S_p", "S_w", "time_s", "attempts", "error")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass
class SiteEntry:
    """One row of SITES, paths resolved."""

    name: str
    survey: Path | None = None
    design: Path | None = None
    site: Path | None = None
    config: Path | None = None

    @property
    def mode(self) -> str:
        if self.survey is not None:
            return "run"
        if self.site is not None and (self.site / "site.tif").exists() and self.design is None:
            return "plan"
        return "layers"


def read_sites(path: Path) -> list[SiteEntry]:
    """The sites of a YAML or CSV list; a one-line error naming the file and the entry otherwise."""
    if not path.is_file():
        raise SitemapError("site list not found", path)
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".csv":
        rows = [{k.strip(): (v or "").strip() for k, v in r.items() if k} for r in csv.DictReader(io.StringIO(text))]
    elif path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise SitemapError(f"not valid YAML ({str(exc).splitlines()[0]})", path) from None
        rows = doc.get("sites") if isinstance(doc, dict) else doc
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise SitemapError("expected a list of sites (name, survey, design, site, config)", path)
    else:
        raise SitemapError("site list must be .yaml, .yml or .csv", path)
    if not rows:
        raise SitemapError("lists no sites", path)
    base = path.parent
    out: list[SiteEntry] = []
    seen: set[str] = set()
    for i, r in enumerate(rows, start=1):
        unknown = set(r) - {"name", "survey", "design", "site", "config"}
        if unknown:
            raise SitemapError(f"site {i}: unknown key(s) {', '.join(sorted(unknown))}", path)
        paths = {k: (base / str(r[k])) if r.get(k) not in (None, "") else None for k in ("survey", "design", "site", "config")}
        name = str(r.get("name") or (paths["site"].name if paths["site"] else "")).strip()
        if not _NAME.match(name):
            raise SitemapError(f"site {i}: name '{name}' must be letters, digits, '.', '_' or '-'", path)
        if name in seen:
            raise SitemapError(f"site {i}: name '{name}' given twice", path)
        seen.add(name)
        e = SiteEntry(name, **paths)
        for k, p in paths.items():
            if p is not None and not p.exists():
                raise SitemapError(f"site '{name}': {k} {p} not found", path)
        if e.survey is not None and e.design is None:
            raise SitemapError(f"site '{name}': a survey needs a design", path)
        if e.survey is None:
            if e.site is None:
                raise SitemapError(f"site '{name}': give survey and design, or site", path)
            if e.mode == "layers" and not ((e.site / "terrain.tif").exists() and e.design is not None):
                raise SitemapError(f"site '{name}': {e.site} has no site.tif (nor terrain.tif with a design)", path)
        out.append(e)
    return out


# -- the task one worker runs -------------------------------------------------------------------

_SITE_FILES_IN = {"plan": ("site.tif", "layers_report.json"), "layers": ("terrain.tif", "rasterize_report.json")}


@dataclass
class SiteJob:
    """What a worker needs for one site: paths it can read (shared) or the bytes (by value)."""

    name: str
    mode: str
    out: str | None = None  # shared: the site directory to write; by value: None
    survey: str | None = None
    design: str | None = None
    site: str | None = None
    config: str | None = None
    files: dict[str, bytes] | None = None  # by value: relative path -> content


def _read_tree(root: Path, prefix: str) -> dict[str, bytes]:
    if root.is_file():
        return {prefix: root.read_bytes()}
    return {f"{prefix}/{p.relative_to(root).as_posix()}": p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def make_job(e: SiteEntry, out_dir: Path, by_value: bool) -> SiteJob:
    if not by_value:
        return SiteJob(e.name, e.mode, out=str((out_dir / e.name).resolve()), survey=_s(e.survey), design=_s(e.design), site=_s(e.site), config=_s(e.config))
    # By value, the job's paths are relative to the worker's scratch directory.
    files: dict[str, bytes] = {}
    job = SiteJob(e.name, e.mode, files=files)
    if e.survey is not None:
        src = e.survey.resolve()
        job.survey = "survey" if src.is_dir() else f"survey{src.suffix}"  # a bag keeps its suffix: the reader goes by it
        files.update(_read_tree(src, job.survey))
    if e.design is not None:
        job.design = f"design{e.design.suffix.lower()}"
        files[job.design] = e.design.read_bytes()
    if e.config is not None:
        job.config = "config.yaml"
        files[job.config] = e.config.read_bytes()
    if e.site is not None:
        for f in _SITE_FILES_IN[e.mode]:
            if (e.site / f).exists():
                files[f"site/{f}"] = (e.site / f).read_bytes()
    return job


def _s(p: Path | None) -> str | None:
    return None if p is None else str(p.resolve())


def _die_with_parent() -> None:
    """Linux: the stage process gets SIGKILL when the worker running it dies, so a
    killed worker leaves no orphan writing to a site its retry is writing too."""
    import ctypes
    import signal

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def plan_site_job(job: SiteJob) -> dict[str, Any]:
    """Run one site's stages with the sitemap CLI in a child process; never raises.

    A child process (not the worker's own interpreter) keeps a stage's memory, a
    native crash and its stderr to that site.
    """
    import json
    import os
    import shutil
    import socket
    import subprocess
    import sys
    import tempfile
    import time

    t0 = time.perf_counter()
    row: dict[str, Any] = {"site": job.name, "success": False, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    tmp = None
    try:
        if job.files is not None:
            tmp = Path(tempfile.mkdtemp(prefix=f"sitemap-batch-{job.name}-"))
            for rel, data in job.files.items():
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                (tmp / rel).write_bytes(data)
            site = tmp / "site"
            site.mkdir(exist_ok=True)
            survey, design, config = (tmp / p if p else None for p in (job.survey, job.design, job.config))
        else:
            site = Path(job.out)  # type: ignore[arg-type]
            site.mkdir(parents=True, exist_ok=True)
            survey = Path(job.survey) if job.survey else None
            design = Path(job.design) if job.design else None
            config = Path(job.config) if job.config else None
            if job.site is not None and Path(job.site).resolve() != site.resolve():
                for f in _SITE_FILES_IN[job.mode]:
                    if (Path(job.site) / f).exists():
                        shutil.copy2(Path(job.site) / f, site / f)
        cfg = ["--config", str(config)] if config is not None else []
        if job.mode == "run":
            steps = [["run", str(survey), str(design), "--site", str(site), *cfg]]
        elif job.mode == "layers":
            steps = [["layers", str(design), "--site", str(site), *cfg], ["plan", "--site", str(site), *cfg]]
        else:
            steps = [["plan", "--site", str(site), *cfg]]
        for args in steps:
            proc = subprocess.run([sys.executable, "-m", "pipelines.cli", *args, "--quiet"], capture_output=True, text=True, preexec_fn=_die_with_parent)
            if proc.returncode != 0:
                lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
                errs = [ln for ln in lines if ln.startswith("sitemap ") and ": error:" in ln]
                row["error"] = (errs or lines or [f"exit status {proc.returncode}"])[-1]
                if proc.returncode < 0:
                    row["error"] = f"sitemap {args[0]} killed by signal {-proc.returncode}"
                break
        else:
            plan = json.loads((site / "plan" / "plan.json").read_text())
            m = plan.get("metrics", {})
            row.update(
                success=True,
                poses=len(plan.get("base_poses", [])),
                coverage=m.get("coverage"),
                S_p=m.get("S_p"),
                S_w=m.get("S_w"),
                plan_time_s=m.get("plan_time_s"),
                error=None,
            )
        if tmp is not None:  # by value: the site directory goes back to the caller
            row["files"] = {p.relative_to(site).as_posix(): p.read_bytes() for p in sorted(site.rglob("*")) if p.is_file()}
    except Exception as exc:  # noqa: BLE001 - a site's failure is its result
        row["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    row["time_s"] = time.perf_counter() - t0
    return row


def write_site_files(dest: Path, files: dict[str, bytes]) -> None:
    """Replace ``dest`` with the returned site directory, never half written (built beside it, then swapped)."""
    from sitemap.io.atomic import atomic_dir

    with atomic_dir(dest) as tmp:
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)


def prune_failed(e: SiteEntry, dest: Path) -> None:
    """A site that failed without sending its directory back (its worker died twice):
    remove what ``dest`` holds from an earlier batch that no longer matches the inputs."""
    from pipelines.provenance import prune_after_failure
    from sitemap.provenance import digest

    if not dest.is_dir():
        return
    if e.site is not None:  # the copied site.tif / terrain.tif must be the one listed
        for f in _SITE_FILES_IN[e.mode][:1]:
            if (dest / f).exists() and (e.site / f).exists() and digest(dest / f)["sha256"] != digest(e.site / f)["sha256"]:
                (dest / f).unlink()
    first = {"run": "register", "layers": "layers", "plan": "plan"}[e.mode]
    prune_after_failure(dest, first, survey=e.survey, design=e.design)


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
