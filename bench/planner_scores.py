"""Numbers derived from the planner benchmark's results: the time-scaling fit, the
coverage ceilings of low-coverage sites, the paired full ÷ zig-zag ratios."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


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
