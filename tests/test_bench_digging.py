"""The digging benchmark's plumbing on a few states (the recorded run is `python -m bench digging`)."""

from __future__ import annotations

import pytest

import bench.bench_digging as bd


@pytest.mark.slow
def test_digging_bench_reports_the_issue_keys():
    res = bd.run(4, 3)
    assert res["states"] == 4 and res["seed"] == 3
    for k in ("optimizer", "grid30", "random30"):
        assert set(res[k]) >= {"mean_error_m3", "p95_error_m3", "median_time_s"}
        assert res[k]["mean_error_m3"] >= 0 and res[k]["evaluations"] == 30
    assert res["exhaustive"]["evaluations"] >= 5000
    assert {v["states"] for v in res["error_by_kind_mean_m3"].values()} == {1}
    assert "Digging planner" in bd.section(res)
