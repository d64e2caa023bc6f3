"""``register`` end to end against the simulator's truth: the grade-control goals.

Two generated surveys with their own seeds and sweep spacings (the benchmark's ablation uses
others): a decimated one, sweeps 2 m / 1.6 s apart with the paper's GPS faults (a 15 s
outage, 20 s of float RTK, five 2-8 m multipath outliers reported as fixed), and a
consecutive 10 Hz one. Each is registered, its map rasterized, and scored
(``sitemap.synth.score``): ATE (absolute, ECEF), the map points' distance to the true
mesh, the DEM ground band against the true bare earth.
"""

from __future__ import annotations

import pytest

from sitemap.io import open_survey
from sitemap.registration import register
from sitemap.synth import GpsFaults, SynthConfig, make_survey
from sitemap.synth.score import registration_errors

pytestmark = pytest.mark.slow

SURVEYS = {
    "decimated_2m": {"seed": 11, "duration_s": 64.0, "sweep_period_s": 1.6, "faults": GpsFaults.paper(64.0)},
    "consecutive_10hz": {"seed": 12, "duration_s": 4.0, "sweep_period_s": 0.1},
}


@pytest.fixture(scope="module", params=sorted(SURVEYS))
def scored(request, tmp_path_factory):
    d = tmp_path_factory.mktemp(request.param)
    truth = make_survey(d / "survey", SynthConfig(columns=512, design_kml=False, **SURVEYS[request.param]))
    res = register(open_survey(d / "survey"))
    err = registration_errors(truth, res.trajectory.times, res.trajectory.poses, res.map_ecef, d)
    print(request.param, {k: round(v, 4) if isinstance(v, float) else v for k, v in err.items()}, res.report["timings_s"])
    return request.param, truth, res, err


# What the code reaches today on these two surveys (one run each), with a margin: a
# regression guard. The 10 Hz survey drives 5 m nearly straight, where roll about the track
# is not observable from GPS (docs/registration.md, Limits): it is kept level, and the map
# carries the terrain's 0.9 deg cross slope, hence its large map error.
BOUNDS = {
    "decimated_2m": {"ate_rmse_m": 0.025, "map_p95_m": 0.06, "ground_rmse_m": 0.028},  # measured 0.015, 0.040, 0.019
    "consecutive_10hz": {"ate_rmse_m": 0.025, "map_p95_m": 0.40, "ground_rmse_m": 0.27},  # measured 0.010, 0.285, 0.192 (was 0.071, 0.437, 0.239)
}
# The grade-control goals.
GOALS = {"ate_rmse_m": 0.025, "map_p95_m": 0.05, "ground_rmse_m": 0.02}
# Goals not reached yet, with the measured value (bench/register.md).
NOT_MET = {
    ("consecutive_10hz", "map_p95_m"): "10 Hz straight 5 m: roll unobservable (kept level: the terrain's 0.9 deg), map p95 29 cm",
    ("consecutive_10hz", "ground_rmse_m"): "10 Hz straight 5 m: roll unobservable (kept level: the terrain's 0.9 deg), ground 19 cm",
}


@pytest.mark.parametrize("metric", sorted(GOALS))
def test_within_todays_accuracy(scored, metric):
    name, truth, res, err = scored
    assert len(res.trajectory) == len(truth.times)
    assert err["ground_cells"] > 50_000
    assert err[metric] <= BOUNDS[name][metric]


@pytest.mark.parametrize("metric", sorted(GOALS))
def test_grade_control_goal(scored, metric, request):
    name, _, _, err = scored
    if (name, metric) in NOT_MET:
        request.applymarker(pytest.mark.xfail(reason=f"grade-control goal not reached yet: {NOT_MET[name, metric]}", strict=False))
    assert err[metric] <= GOALS[metric]


def test_gps_faults_handled_on_the_decimated_survey(scored):
    name, truth, res, _ = scored
    if name != "decimated_2m":
        pytest.skip("no faults on the 10 Hz survey")
    rep = res.report
    assert set(rep["gps"]["rejected_outliers"]["rows"]) == set(truth.outlier_rows.tolist())
    assert rep["odometry_breaks"] == []
    assert rep["odometry_gps_guided"] > 0.25 * len(truth.times)  # GPS-seeded ICP where the fixes are RTK
