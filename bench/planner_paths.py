"""The navigation part of the planner benchmark (``--paths-reference``): some RRT* legs
planned again with one long run each, for the length ratios."""

from __future__ import annotations

from typing import Any


def add_reference_ratios(summaries: list[dict[str, Any]], site_lists: dict[str, list[Any]], machine: Any, k: int) -> None:
    """Into each summary with navigation results, ``reference_20s``: ``k`` legs re-planned with one 20 s run each."""
    from planning.bench.navigation import reference_ratios
    from planning.bench.runner import RunSpec, plan_site_poses

    def poses_of(site: Any) -> Any:  # a BenchSite -> its full-planner base poses
        return plan_site_poses(site, RunSpec("full", machine))[0]

    for s in summaries:
        if s.get("navigation"):
            s["navigation"]["reference_20s"] = reference_ratios(s, site_lists[s["dataset"]], machine, k, poses_of)
