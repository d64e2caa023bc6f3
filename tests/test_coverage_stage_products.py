"""The global planner's stages make new products and never edit their inputs.

The θ search holds many θ plans at once and the dig-order repair goes back to earlier
ones, so a stage that wrote into a plan it was given would change what another stage
sees. Every plan handed to the repair is fingerprinted before (its DP solution, its
terms, every candidate pattern's feasibility, cost and reason) and compared after the
whole search of the area has finished.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from planning.config import PlannerConfig
from planning.coverage import orientation, repair
from planning.coverage.local_site import local_site
from planning.coverage.theta_plan import AreaContext, ThetaPlan
from sitemap.machine import MachineProfile

M = MachineProfile()
DATA = Path(__file__).resolve().parents[1] / "data" / "benchmarks"


def _fingerprint(tp: ThetaPlan) -> tuple:
    cands = tuple((id(p), p.feasible, p.cost, p.reason, p.n_poses) for c in tp.candidates for p in c)
    return (id(tp.dp), tp.dp.cost, tuple(id(p) for p in tp.dp.patterns), tuple(sorted(tp.terms.items())), tp.warnings, tp.ranked_thetas, cands)


def test_the_search_and_the_repair_leave_their_input_plans_unchanged(monkeypatch):
    """Exterior Foundations way/791081533: the repair rules patterns out and re-runs
    the DP on several θ plans; none of the plans it was given changes."""
    from planning.bench.datasets import building_site, read_footprints

    fid = "way/791081533"
    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    site = building_site("exterior", fid, fp.polygons[fp.ids.index(fid)])
    cfg = PlannerConfig(theta_step_deg=45, theta_refine_deg=0)  # 6 orientations: enough plans for the repair
    loc = local_site(site.dig, M, cfg, site.obstacles, None, site.no_drive())
    given: list[tuple[ThetaPlan, tuple]] = []
    changed: list[int] = []
    verify, rep = repair.verify_dig_order, repair.repair_dig_order

    def spy_verify(ctx, tp, *a, **k):  # noqa: ANN001, ANN002, ANN003
        given.append((tp, _fingerprint(tp)))
        out = verify(ctx, tp, *a, **k)
        changed.append(out is not None and out is not tp)
        return out

    def spy_repair(ctx, tp, *a, **k):  # noqa: ANN001, ANN002, ANN003
        given.append((tp, _fingerprint(tp)))
        return rep(ctx, tp, *a, **k)

    monkeypatch.setattr(orientation, "verify_dig_order", spy_verify)
    monkeypatch.setattr(repair, "repair_dig_order", spy_repair)
    for i, poly in enumerate(loc.areas):
        orientation.optimise_orientation(AreaContext(i, poly, M, cfg, loc.static, loc.dump))
    assert len(given) >= 2 and any(changed)  # the repair did make new plans here
    for tp, before in given:
        assert _fingerprint(tp) == before
    with pytest.raises(dataclasses.FrozenInstanceError):
        given[0][0].dp = None
