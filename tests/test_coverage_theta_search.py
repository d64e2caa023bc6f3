"""The θ search's cut: orientations whose J is bound to rank too low are cut short,
and the search still picks what the exhaustive search (``theta_prune_rank=0``) picks.

Generated areas with a known best orientation: a long rectangle at a known angle
(lanes along its long side: fewest turns, lane ends, stands) and the same with a
building in it (several Boustrophedon cells). The cut's exactness rests on
:func:`planning.coverage.theta_plan.cell_lower_bound` never exceeding a cell's
cheapest feasible pattern, checked here at every orientation.
"""

from __future__ import annotations

import math

import pytest
from shapely import affinity
from shapely.geometry import box

from planning.config import PlannerConfig
from planning.coverage import orientation
from planning.coverage.collision import Blocker
from planning.coverage.objective import angle_diff
from planning.coverage.theta_plan import AreaContext, cell_lower_bound, evaluate_theta
from sitemap.machine import MachineProfile

M = MachineProfile()
ANGLE = math.radians(35.0)  # off the 15° grid: the search must find it through φ or the refinement


def _rectangle(w: float = 150.0, h: float = 45.0):
    return affinity.rotate(box(0.0, 0.0, w, h), ANGLE, origin=(0.0, 0.0), use_radians=True)


def _with_building():
    """The rectangle with a 20 × 12 m building in it: cells around it, and an obstacle."""
    building = affinity.rotate(box(60.0, 15.0, 80.0, 27.0), ANGLE, origin=(0.0, 0.0), use_radians=True)
    return _rectangle().difference(building), Blocker(building)


def _ctx(poly, static, cfg: PlannerConfig) -> AreaContext:
    return AreaContext(0, poly, M, cfg, static, None)


CASES = {"rectangle": lambda: (_rectangle(), Blocker(None)), "with building": _with_building}


@pytest.mark.parametrize("case", list(CASES))
def test_the_cell_bound_never_exceeds_the_cheapest_pattern(case):
    poly, static = CASES[case]()
    ctx = _ctx(poly, static, PlannerConfig())
    for deg in range(0, 180, 45):
        theta = math.radians(deg)
        tp = evaluate_theta(ctx, theta)
        assert tp.feasible
        total = ctx.objective.c_ax * angle_diff(theta, ctx.phi)
        for cand in tp.candidates:
            c = cand[0].cell
            lb = cell_lower_bound(ctx, theta, tp.cells[c])
            assert lb <= min(p.cost for p in cand if p.feasible) + 1e-9, (deg, c)
            total += lb
        assert total <= tp.J + 1e-9, deg


def _search(poly, static, rank: int, monkeypatch, reject: int = 0):
    """The chosen plan, the θ plans evaluated in full and those cut short; the first
    ``reject`` plans handed to the dig-order repair are refused (as if they stood on dug ground)."""
    full, cut, handed = [], [], []
    ev, verify = orientation.evaluate_theta, orientation.verify_dig_order

    def spy_eval(ctx, t, *a, **k):  # noqa: ANN001, ANN002, ANN003
        tp = ev(ctx, t, *a, **k)
        (cut if tp.pruned else full).append(tp)
        return tp

    def spy_verify(ctx, tp, *a, **k):  # noqa: ANN001, ANN002, ANN003
        handed.append(tp.theta)
        return None if len(handed) <= reject else verify(ctx, tp, *a, **k)

    monkeypatch.setattr(orientation, "evaluate_theta", spy_eval)
    monkeypatch.setattr(orientation, "verify_dig_order", spy_verify)
    # 8 orientations (30° steps, φ and φ + 90°; no refinement): enough to cut, cheap
    cfg = PlannerConfig(theta_prune_rank=rank, coverage_stands=False, theta_step_deg=30.0, theta_refine_deg=0.0)
    tp = orientation.optimise_orientation(_ctx(poly, static, cfg))
    monkeypatch.undo()
    return tp, full, cut, handed


@pytest.mark.parametrize("case", list(CASES))
def test_the_cut_picks_the_exhaustive_searchs_orientation(case, monkeypatch):
    poly, static = CASES[case]()
    exhaustive, full0, cut0, _ = _search(poly, static, 0, monkeypatch)
    chosen, full, cut, _ = _search(poly, static, 1, monkeypatch)
    assert not cut0 and cut  # the exhaustive search cuts nothing; the bound does cut here
    assert len(full) < len(full0)
    assert angle_diff(exhaustive.theta, ANGLE) < math.radians(1.0)  # lanes along the long side
    assert chosen.theta == exhaustive.theta and chosen.J == pytest.approx(exhaustive.J, abs=1e-9)


def test_a_refused_plan_hands_the_repair_the_exhaustive_ranking(monkeypatch):
    """If the best θ plans fail the dig-order repair, the next ones come in the exhaustive
    search's order of J: a cut orientation is planned in full when its turn could come."""
    poly, static = _rectangle(), Blocker(None)
    _, _, _, order0 = _search(poly, static, 0, monkeypatch, reject=4)
    _, _, cut, order = _search(poly, static, 1, monkeypatch, reject=4)
    assert cut and order == order0
