"""The task one batch worker runs: a site's inputs (by path or by value), its stages in a
child process, and the site directory written back atomically on the caller's side."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.batch_sites import SiteEntry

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
