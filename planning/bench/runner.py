"""Run a planner over benchmark sites (dask-parallel) and summarise like the paper's Tables 2-3.

Each site is planned and evaluated in one task; with ``workers > 1`` tasks run on a
dask.distributed LocalCluster of single-threaded worker processes (one site a
core, so the planning times are single-core times), otherwise in this process.
"""

from __future__ import annotations

import contextlib
import logging
import math
import statistics
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, Field

from planning.bench.datasets import BenchSite, DatasetConfig
from planning.bench.metrics import MetricsConfig, evaluate
from sitemap.machine import MachineProfile

PLANNERS = ("full", "zigzag")
SCORES = ("S_p", "S_w", "S_w_digbench", "coverage", "coverage_strict")
log = logging.getLogger(__name__)


class BenchConfig(BaseModel):
    """The ``bench:`` section of a config YAML."""

    datasets: DatasetConfig = Field(default_factory=DatasetConfig)
    metrics: MetricsConfig = Field(default_factory=MetricsConfig)


@dataclass
class RunSpec:
    """What to run on every site."""

    planner: str = "full"
    machine: MachineProfile = field(default_factory=MachineProfile)
    planner_config: Any = None  # planning.config.PlannerConfig for the full planner
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    paths: bool = False  # also plan and re-check every leg between the poses (planning.navigation)
    navigation: Any = None  # planning.navigation.NavigationConfig (None: defaults)
    poses_cache: str | None = None  # a folder of base poses (DATASET/ID.npy) reused instead of planning again
    # With paths: a plan with undrivable legs is planned again at the next-ranked θ
    # (planning.coverage.leg_feedback), as `sitemap plan` does; the results are those plans'.
    leg_feedback: bool = True

    @property
    def orientation_optimization(self) -> bool:
        if self.planner != "full":
            return False
        return bool(getattr(self.planner_config, "optimize_orientation", True))


def plan_site_poses(site: BenchSite, spec: RunSpec) -> tuple[np.ndarray, dict[str, Any]]:
    """Plan one site; the base poses (N x 3) in execution order and planner facts."""
    if spec.planner == "zigzag":
        from planning.bench.zigzag import zigzag_plan

        res = zigzag_plan(site, spec.machine)
        plan = res.plan
        extra = {"n_dropped_collision": res.n_dropped_collision, "n_dropped_off_map": res.n_dropped_off_map}
    elif spec.planner == "full":
        from planning.config import PlannerConfig
        from planning.coverage.planner import plan_areas

        cfg = spec.planner_config if spec.planner_config is not None else PlannerConfig()
        plan = plan_areas(site.dig, spec.machine, cfg, obstacles=site.obstacles, dump=None, no_drive=site.no_drive(), crs=site.crs)
        extra = {"n_cells": len(plan.cells), "n_lanes": len(plan.lanes)}
    else:
        raise ValueError(f"unknown planner {spec.planner!r} (one of {', '.join(PLANNERS)})")
    poses = np.array([[p.x, p.y, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)
    return poses, extra


def _cached_poses(site: BenchSite, spec: RunSpec) -> tuple[np.ndarray, dict[str, Any]]:
    """``plan_site_poses``, or the poses a run with the same ``poses_cache`` stored (a
    navigation re-run then skips the global planner; its ``plan_time_s`` is the load's)."""
    if not spec.poses_cache:
        return plan_site_poses(site, spec)
    from pathlib import Path

    f = Path(spec.poses_cache) / site.dataset / f"{site.id}.npz"
    if f.exists():
        with np.load(f, allow_pickle=False) as z:
            return z["poses"], {"poses_cached": True}
    poses, extra = plan_site_poses(site, spec)
    f.parent.mkdir(parents=True, exist_ok=True)
    tmp = f.with_suffix(".tmp.npz")
    np.savez(tmp, poses=poses)
    tmp.replace(f)  # whole or absent
    return poses, extra


def run_site(site: BenchSite, spec: RunSpec) -> dict[str, Any]:
    """Plan and evaluate one site; never raises (a failure is a result)."""
    row: dict[str, Any] = {"id": site.id, "dig_area_m2": site.dig_area_m2, "n_areas": site.n_areas}
    t0 = time.perf_counter()
    try:
        poses, extra = _cached_poses(site, spec)
    except Exception as exc:  # noqa: BLE001 - a benchmark records failures and goes on
        from planning.coverage import PlanningInfeasible

        row["plan_time_s"] = time.perf_counter() - t0
        row["success"] = False
        if isinstance(exc, PlanningInfeasible):
            row["error"] = f"infeasible: {exc}"
        else:
            row["error"] = f"planner error: {type(exc).__name__}: {exc}"
            row["traceback"] = traceback.format_exc(limit=8)
        return row
    row["plan_time_s"] = time.perf_counter() - t0
    m = evaluate(site, poses, spec.machine, spec.metrics)
    row.update(m.as_dict())
    row.update(extra)
    row["error"] = "; ".join(m.reasons) if m.reasons else None
    if spec.paths:
        from planning.bench.navigation import navigate_poses

        try:
            nav = navigate_poses(site, poses, spec.machine, spec.navigation)
            row["navigation"] = nav
            if nav["solved"] < nav["legs"] and spec.leg_feedback and spec.planner == "full":
                t1 = time.perf_counter()
                poses, row["navigation"], row["leg_feedback"] = _feedback(site, spec, poses, nav)
                row["plan_time_s"] += time.perf_counter() - t1
                m = evaluate(site, poses, spec.machine, spec.metrics)  # the scores of the plan shipped
                row.update(m.as_dict())
                row["error"] = "; ".join(m.reasons) if m.reasons else None
        except Exception as exc:  # noqa: BLE001 - recorded, the site's planner result stands
            row["navigation_error"] = f"{type(exc).__name__}: {exc}"
            row["traceback"] = traceback.format_exc(limit=8)
    return row


def _feedback(site: BenchSite, spec: RunSpec, poses: np.ndarray, nav: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any], dict[str, Any]]:
    """The poses, navigation and feedback record of the plan ``plan_checked`` ships for a
    site whose plan (``poses``, navigated in ``nav``) has undrivable legs."""
    from planning.bench.navigation import navigate_poses
    from planning.config import PlannerConfig
    from planning.coverage.leg_feedback import plan_checked
    from planning.coverage.planner import plan_areas
    from planning.navigation import NavigationConfig

    cfg = spec.planner_config if spec.planner_config is not None else PlannerConfig()
    runs = {poses.tobytes(): nav}  # a plan's navigation, by its poses: each plan is navigated once

    def poses_of(plan: Any) -> np.ndarray:
        return np.array([[p.x, p.y, p.yaw] for p in plan.base_poses], dtype=np.float64).reshape(-1, 3)

    def check(plan: Any) -> list[int]:
        xy = poses_of(plan)
        if xy.tobytes() not in runs:
            runs[xy.tobytes()] = navigate_poses(site, xy, spec.machine, spec.navigation)
        return [leg["from"] for leg in runs[xy.tobytes()]["per_leg"] if not leg["solved"]]

    c0 = time.process_time()
    alternatives = (spec.navigation or NavigationConfig()).replan_alternatives
    plan = plan_checked(
        lambda **kw: plan_areas(site.dig, spec.machine, cfg, obstacles=site.obstacles, no_drive=site.no_drive(), crs=site.crs, **kw), check, alternatives
    )
    shipped = poses_of(plan)
    keys = ("undrivable_legs_first", "undrivable_legs", "replans", "replan_cpu_s")
    record: dict[str, Any] = {k: plan.metrics.extra[k] for k in keys if k in plan.metrics.extra}
    record["cpu_s_total"] = time.process_time() - c0  # the re-plans and their navigation, the first plan's again included
    return shipped, runs[shipped.tobytes()], record


def run_sites(
    sites: Sequence[BenchSite],
    spec: RunSpec,
    workers: int = 1,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    client: Any = None,
) -> list[dict[str, Any]]:
    """Results of every site, in the sites' order; ``on_done`` is called as each finishes.

    ``client``: a dask.distributed Client to run on (several runs can share one
    cluster); without one, ``workers > 1`` starts a LocalCluster for this call and
    ``workers == 1`` runs in this process.
    """
    if client is not None:
        return _run_on(client, sites, spec, on_done)
    if workers <= 1 or len(sites) <= 1:
        out = []
        for s in sites:
            r = run_site(s, spec)
            out.append(r)
            if on_done:
                on_done(r)
        return out
    with local_cluster(min(workers, len(sites))) as client:
        return _run_on(client, sites, spec, on_done)


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator[Any]:
    """A dask.distributed Client on single-threaded worker processes, quiet (sitemap.cluster)."""
    from sitemap.cluster import local_cluster as _local

    with _local(workers) as client:
        yield client


def _run_job(job: tuple[BenchSite, RunSpec]) -> dict[str, Any]:
    return run_site(*job)


def _run_on(client: Any, sites: Sequence[BenchSite], spec: RunSpec, on_done: Callable[[dict[str, Any]], None] | None) -> list[dict[str, Any]]:
    """Every site once, in the sites' order. A site whose worker died (a segfault, killed
    for memory) is run once more, then recorded as a ``worker error`` and the run goes on."""
    from sitemap.cluster import run_each

    jobs = {str(i): (s, spec) for i, s in enumerate(sites)}

    def done(key: str, r: dict[str, Any]) -> None:
        if "id" not in r:  # the task did not return: the worker died twice, or the task failed to run
            r.update(id=sites[int(key)].id, error=f"worker error: {r.get('error')}", plan_time_s=math.nan)
        if on_done:
            on_done(r)

    results = run_each(client, jobs, _run_job, on_done=done, prefix="bench")
    return [results[str(i)] for i in range(len(sites))]


# -- summaries -------------------------------------------------------------------------------


def _mean_std(values: list[float]) -> dict[str, float | None]:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"mean": None, "std": None}
    return {"mean": float(np.mean(v)), "std": float(np.std(v))}


def summarize(results: list[dict[str, Any]], dataset: str, spec: RunSpec, attribution: str | None = None, source: str | None = None) -> dict[str, Any]:
    """The benchmark result of one dataset (CONTRACTS.md §5 keys first).

    Means and standard deviations are over the successful sites, as digbench
    reports them; success rate and planning times are over all sites.
    """
    ok = [r for r in results if r.get("success")]
    times = [r["plan_time_s"] for r in results if r.get("plan_time_s") is not None and math.isfinite(r["plan_time_s"])]
    out: dict[str, Any] = {
        "dataset": dataset,
        "sites": len(results),
        "success_rate": (len(ok) / len(results)) if results else None,
    }
    for k in SCORES:
        out[k] = _mean_std([r.get(k) for r in ok])
    out["plan_time_s"] = {
        "median": float(statistics.median(times)) if times else None,
        "max": float(max(times)) if times else None,
        "total": float(sum(times)) if times else None,
    }
    if spec.paths:
        from planning.bench.navigation import summarize_navigation

        out["navigation"] = summarize_navigation(results)
    out["planner"] = spec.planner
    out["orientation_optimization"] = spec.orientation_optimization
    out["succeeded"] = len(ok)
    out["means_over"] = "successful sites"
    out["machine"] = spec.machine.name
    out["r_max_m"] = spec.machine.r_max
    if source:
        out["footprints"] = source
    out["attribution"] = attribution
    out["per_site"] = results
    return out


def format_mean_std(d: dict[str, float | None], digits: int = 2) -> str:
    if d.get("mean") is None:
        return "-"
    return f"{d['mean']:.{digits}f} ({d['std']:.{digits}f})"


def results_table(summaries: list[dict[str, Any]], title: str = "Planner benchmark"):
    """A rich table in the shape of the paper's Tables 2 (S_p, S_w) and 3 (success, coverage)."""
    from rich.table import Table

    t = Table(title=title)
    for col, just in [
        ("dataset", "left"),
        ("planner", "left"),
        ("θ opt", "center"),
        ("sites", "right"),
        ("success", "right"),
        ("S_p", "right"),
        ("S_w", "right"),
        ("S_w dgb", "right"),
        ("coverage", "right"),
        ("strict", "right"),
        ("t med/max s", "right"),
    ]:
        t.add_column(col, justify=just)  # type: ignore[arg-type]
    for s in summaries:
        pt = s["plan_time_s"]
        t.add_row(
            s["dataset"],
            s["planner"],
            "yes" if s["orientation_optimization"] else "no",
            str(s["sites"]),
            "-" if s["success_rate"] is None else f"{100 * s['success_rate']:.1f} %",
            format_mean_std(s["S_p"]),
            format_mean_std(s["S_w"]),
            format_mean_std(s["S_w_digbench"]),
            format_mean_std(s["coverage"], 3),
            format_mean_std(s["coverage_strict"], 3),
            "-" if pt["median"] is None else f"{pt['median']:.2f} / {pt['max']:.2f}",
        )
    return t


CSV_COLUMNS = (
    "dataset",
    "planner",
    "orientation_optimization",
    "id",
    "success",
    "n_poses",
    "n_areas",
    "dig_area_m2",
    "path_length_m",
    "S_p",
    "S_w",
    "S_w_digbench",
    "coverage",
    "coverage_strict",
    "n_collisions",
    "n_off_map",
    "n_on_dug",
    "plan_time_s",
    "error",
)


def csv_text(summaries: list[dict[str, Any]]) -> str:
    """Per-site rows of one or more summaries; the data's attribution leads as comment lines."""
    import csv
    import io

    buf = io.StringIO()
    notes = []
    for s in summaries:
        if s.get("attribution") and f"# {s['attribution']}" not in notes:
            notes.append(f"# {s['attribution']}")
    for n in notes:
        buf.write(n + "\n")
    w = csv.DictWriter(buf, fieldnames=list(CSV_COLUMNS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for s in summaries:
        for r in s["per_site"]:
            row = {k: r.get(k) for k in CSV_COLUMNS}
            row.update(dataset=s["dataset"], planner=s["planner"], orientation_optimization=s["orientation_optimization"])
            for k, v in row.items():
                if isinstance(v, float):
                    row[k] = "" if not math.isfinite(v) else f"{v:.6g}"
            w.writerow(row)
    return buf.getvalue()
