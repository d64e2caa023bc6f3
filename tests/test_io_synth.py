"""The readers on surveys from the simulator (sitemap.synth), checked against its ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitemap.io import open_survey
from sitemap.io.bagwrite import write_bag
from sitemap.io.survey import check_time_overlap

FORMATS = ("pcd", "pcd-ascii", "ply", "las", "laz", "bin")


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    from sitemap.synth import GpsFaults, SynthConfig, WorldConfig, build_world, make_survey

    # an outage and a float-RTK period fitted into a 2 s survey (GPS runs 1 s before and after it)
    FAULTS = GpsFaults(outage=(-0.5, 0.6), float_period=(0.8, 0.8, 0.3))
    world = build_world(WorldConfig())
    root = tmp_path_factory.mktemp("synth")
    truths = {}
    for fmt in FORMATS:
        cfg = SynthConfig(
            duration_s=2.0,
            beams=16,
            columns=256,
            sweep_period_s=0.5,
            scan_format=fmt,
            design_kml=False,
            timestamps_txt=fmt == "ply",
            time_offset_s=0.02,
            faults=FAULTS if fmt == "laz" else None,
        )
        truths[fmt] = make_survey(root / fmt, cfg, world=world)
    return root, truths


@pytest.mark.parametrize("fmt", FORMATS)
def test_synth_survey_matches_truth(synth, fmt: str) -> None:
    root, truths = synth
    truth = truths[fmt]
    survey = open_survey(root / fmt)
    np.testing.assert_allclose(survey.times(), truth.times, atol=1e-6, rtol=0)
    np.testing.assert_allclose(survey.gps.time, truth.gps_times, atol=1e-9, rtol=0)
    assert survey.config.lever_arm == tuple(truth.config.lever_arm)
    assert survey.config.time_offset_s == 0.02
    check_time_overlap(survey)
    n = 0
    for sweep in survey.sweeps():
        assert len(sweep.points) > 500
        if fmt == "bin":
            assert sweep.times is None
            t = np.zeros(len(sweep.points))
        else:
            assert sweep.times.min() >= 0 and sweep.times.max() < 0.1
            t = sweep.times
        # read back and put through the true per-point poses, the points lie on the true surface
        d = truth.world.distance_to_surface(truth.points_enu(sweep.points, sweep.time, t))
        limit = 0.1 if fmt == "bin" else 0.01  # no per-point time: motion blur of one rotation
        assert np.sqrt(np.mean(d**2)) < max(limit, 2 * truth.config.range_noise_m)
        n += 1
    assert n == len(truth.times) and survey.skipped == []


def test_synth_formats_agree(synth) -> None:
    root, _ = synth
    ref = [s.points for s in open_survey(root / "pcd").sweeps()]
    for fmt in FORMATS[1:]:
        for a, b in zip(ref, (s.points for s in open_survey(root / fmt).sweeps()), strict=True):
            # same seed, same sweeps: float32 in PCD/PLY/bin, 1 mm quantised in LAS/LAZ
            assert np.max(np.abs(a - b)) <= (0.0005 + 1e-5 if fmt in ("las", "laz") else 1e-6)


def test_synth_faulty_gps_through_bags(synth, tmp_path: Path) -> None:
    root, truths = synth
    src = open_survey(root / "laz")
    assert (src.gps.fix == 0).any() and (src.gps.fix == 2).any()  # outage and float period present
    for kind, name in (("ros1", "s.bag"), ("ros2-mcap", "s_mcap")):
        bag = open_survey(write_bag(src, tmp_path / name, kind))
        np.testing.assert_array_equal(bag.gps.fix, src.gps.fix)
        np.testing.assert_array_equal(np.isnan(bag.gps.lat), np.isnan(src.gps.lat))
        np.testing.assert_allclose(bag.gps.std, src.gps.std, rtol=1e-12)
        for a, b in zip(src.sweeps(), bag.sweeps(), strict=True):
            np.testing.assert_array_equal(a.points, b.points)  # LAS values need float64 fields: kept
            np.testing.assert_allclose(a.times, b.times, atol=1e-9)
