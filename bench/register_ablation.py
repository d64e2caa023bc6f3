"""Ablation of the registration error sources on the simulator's truth.

    python -m bench.bench_register --ablation      # (also: python -m bench register --ablation)

Two generated surveys (seeds and spacings the tests do not use): a decimated one
(sweeps 1.5 m / 1.2 s apart, the paper's GPS faults: an outage, a float period, five
multipath outliers) and a consecutive 10 Hz one. One row per variant; each is the whole
chain sweeps -> poses -> map -> ``rasterize`` -> terrain ``ground`` band, scored against
the truth:

* ATE: RMSE of the sweep positions against the true ones (ECEF, no alignment);
* map p95: 95th percentile of the map points' distance to the true surface mesh;
* DEM ground RMSE: the ``ground`` band against the true bare earth, over the site's cells
  that hold points and show bare ground (elevation within 5 cm of ground), none filled;
* time: the registration work of the variant (the odometry pass is run once per distinct
  odometry setting and its time is counted in every row that uses it).

Variants: the true poses (each point at its own firing time: the floor of map + DEM),
odometry only (one rigid fit to GPS), GPS only (positions from the fixes, attitude from
the fitted odometry), fused (the default pipeline), deskew off, KISS-ICP voxel size, map
voxel 0.01 m (about every point) instead of 0.05 m centroids, KISS-ICP's steps instead of
the GICP-refined ones, GPS as one value a keyframe instead of a factor a fix, GICP on
KISS-ICP's deskew (not iterated), KISS-ICP on every 10 Hz sweep, the tilt left to GPS on a
straight track, and the lever
arm / time offset estimated by the graph or kept fixed, at the right values and 5 cm / 30 ms
off.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sitemap.synth.score import registration_errors

LEVER_ERROR_M = (0.05, -0.05, 0.05)
TIME_OFFSET_ERROR_S = 0.03


@dataclass
class Case:
    name: str
    dir: Path
    truth: Any
    spacing: str


def surveys(work: Path) -> list[Case]:
    from sitemap.synth import GpsFaults, SynthConfig, load_truth, make_survey

    specs = [
        ("decimated", "1.5 m / 1.2 s apart, GPS faults", {"seed": 7, "duration_s": 72.0, "sweep_period_s": 1.2, "faults": GpsFaults.paper(72.0)}),
        ("10hz", "consecutive 10 Hz", {"seed": 3, "duration_s": 6.0, "sweep_period_s": 0.1}),
    ]
    out = []
    for name, spacing, kw in specs:
        d = work / f"ablation_{name}"
        if (d / "truth" / "world.json").exists():
            truth = load_truth(d)
        else:
            truth = make_survey(d, SynthConfig(columns=512, design_kml=False, **kw))
        out.append(Case(name, d, truth, spacing))
    return out


# -- variants --------------------------------------------------------------------------------
def _gps_at(meas, times: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    from sitemap.registration.gps import interpolate, spikes

    enu, _, ok, _ = interpolate(meas, ~spikes(meas), times, max_gap_s)
    return enu, ok


def _odometry_aligned(run, meas, lever: np.ndarray, cfg) -> np.ndarray:
    """Odometry poses (reference times) in ENU by one weighted rigid fit of its antenna track to GPS."""
    from sitemap.registration import se3
    from sitemap.registration.gps import align

    enu, ok = _gps_at(meas, run.times, cfg.gps.max_gap_s)
    ant = np.stack([se3.apply(P, lever[None])[0] for P in run.poses])
    A = align(ant[ok], enu[ok], np.full((int(ok.sum()), 3), 0.02))
    return np.einsum("ij,njk->nik", A, run.poses)


def _gps_only(run, meas, lever: np.ndarray, cfg) -> np.ndarray:
    """Positions from GPS (minus the lever arm), attitude from the fitted odometry; outage spans interpolated."""
    P = _odometry_aligned(run, meas, lever, cfg)
    enu, ok = _gps_at(meas, run.times, cfg.gps.max_gap_s)
    pos = enu - np.einsum("nij,j->ni", P[:, :3, :3], lever)
    for a in range(3):
        pos[~ok, a] = np.interp(run.times[~ok], run.times[ok], pos[ok, a])
    P = P.copy()
    P[:, :3, 3] = pos
    return P


def _truth_map(case: Case, cache, cfg):
    from sitemap.registration.mapping import VoxelMap

    vm = VoxelMap(cfg.mapping.voxel_m, cfg.mapping.chunk_points)
    for sw in cache.sweeps():
        vm.add(case.truth.points_enu(sw.points, sw.time, sw.times))
    return vm


def run_variant(case: Case, cfg, mode: str, survey_override: dict | None, odo_cache: dict, work: Path) -> dict:
    """One variant end to end; ``odo_cache`` keeps odometry passes by their settings."""
    from sitemap.io import open_survey
    from sitemap.registration.gps import anchor_frame, measurements
    from sitemap.registration.odometry import Odometry, to_sweep_times
    from sitemap.registration.pipeline import (
        filtered_map,
        georeference,
        map_pass,
        odometry_pass,
    )
    from sitemap.registration.sweepcache import SweepCache

    s = open_survey(case.dir)
    if survey_override:
        s.config = s.config.model_copy(update=survey_override)
    frame = anchor_frame(s.gps)
    meas = measurements(s.gps, frame, s.config.time_offset_s, cfg.gps)
    lever = np.asarray(s.config.lever_arm, np.float64)
    # (a 30 ms offset error barely moves the GPS-guided odometry: shared; refine.enabled only
    # changes what the graph takes from the same pass)
    key = (cfg.odometry.model_dump_json(), cfg.refine.model_copy(update={"enabled": True}).model_dump_json())
    odo = Odometry(cfg.odometry, s.config.min_range_m, s.config.max_range_m)
    if key not in odo_cache:
        cache = SweepCache(s.config.min_range_m, s.config.max_range_m)
        odo_cache.setdefault("_caches", []).append(cache)
        t0 = time.perf_counter()
        run = odometry_pass(s, odo, cfg, meas=meas, cache=cache)
        odo_cache[key] = (run, time.perf_counter() - t0, cache)
    run, t_odo, cache = odo_cache[key]
    t1 = time.perf_counter()
    extra: dict = {}
    if mode == "truth":
        vm = _truth_map(case, cache, cfg)
        times = run.sweep_times
        poses_ecef = case.truth.trajectory_ecef.poses[np.searchsorted(case.truth.times, times)]
        map_ecef = case.truth.world.frame.enu_to_ecef(filtered_map(vm, cfg)[0])
        t_odo = 0.0
    else:
        if mode == "fused":
            geo = georeference(s, run, frame, meas, cfg)
            ref_poses = geo.poses
            extra = dict(getattr(geo, "calibration", None) or {})
        elif mode == "odometry":
            ref_poses = _odometry_aligned(run, meas, lever, cfg)
        elif mode == "gps":
            ref_poses = _gps_only(run, meas, lever, cfg)
        else:
            raise ValueError(mode)
        poses = to_sweep_times(run.times, ref_poses, run.sweep_times)
        vm = map_pass(s, odo, run, poses, cfg, cache=cache)
        map_ecef = frame.enu_to_ecef(filtered_map(vm, cfg)[0])
        poses_ecef = frame.pose_enu_to_ecef(poses)
        times = run.sweep_times
    t_own = time.perf_counter() - t1
    row = {"time_s": t_odo + t_own, "odometry_s": t_odo}
    row.update(registration_errors(case.truth, times, poses_ecef, map_ecef, work))
    row.update(extra)
    return row


def variants() -> list[tuple[str, dict, str, dict | None]]:
    """(name, RegisterConfig overrides, mode, survey.yaml overrides as a function of the true ones)."""
    return [
        ("true poses -> map -> DEM (floor)", {}, "truth", None),
        ("odometry only (rigid fit to GPS)", {}, "odometry", None),
        ("GPS only (attitude from odometry)", {}, "gps", None),
        ("fused (default)", {}, "fused", None),
        ("fused, constant-velocity ICP guess (no GPS guess)", {"odometry": {"gps_guess": False}}, "fused", None),
        ("fused, deskew off", {"odometry": {"deskew": False}}, "fused", None),
        ("fused, KISS-ICP voxel 0.3 m (default 0.6)", {"odometry": {"voxel_size": 0.3}}, "fused", None),
        ("fused, map voxel 0.01 m (~every point)", {"mapping": {"voxel_m": 0.01}}, "fused", None),
        ("fused, KISS-ICP steps (no GICP refinement)", {"refine": {"enabled": False}}, "fused", None),
        ("fused, GPS one value a keyframe (not a factor a fix)", {"gps": {"factors": "per_keyframe"}}, "fused", None),
        ("fused, deskew not iterated (KISS-ICP's deskew for GICP)", {"refine": {"deskew_iterations": 1}}, "fused", None),
        ("fused, KISS-ICP on every sweep (odometry.min_step_s 0)", {"odometry": {"min_step_s": 0.0}}, "fused", None),
        ("fused, tilt free on a straight track (level prior 10 deg)", {"graph": {"straight_level_sigma_deg": 10.0}}, "fused", None),
        ("fused, lever arm & time offset estimated (right values)", {"calibration": _ESTIMATE}, "fused", None),
        ("fused, lever arm +5 cm & time offset +30 ms, fixed", {}, "fused", {"perturb": True}),
        ("fused, lever arm +5 cm & time offset +30 ms, estimated", {"calibration": _ESTIMATE}, "fused", {"perturb": True}),
    ]


_ESTIMATE = {"estimate_lever_arm": True, "estimate_time_offset": True}


def ablation(work: Path, only: list[str] | None = None, log=print, variant_filter: list[str] | None = None) -> list[dict]:
    from sitemap.registration.config import RegisterConfig

    rows = []
    for case in surveys(work):
        if only and case.name not in only:
            continue
        odo_cache: dict = {}
        try:
            for name, over, mode, sv in variants():
                if variant_filter and not any(f in name for f in variant_filter):
                    continue
                cfg = RegisterConfig.model_validate(over)
                survey_override = None
                if sv and sv.get("perturb"):
                    from sitemap.io import open_survey

                    c = open_survey(case.dir).config
                    survey_override = {
                        "lever_arm": tuple(float(a + b) for a, b in zip(c.lever_arm, LEVER_ERROR_M)),
                        "time_offset_s": float(c.time_offset_s + TIME_OFFSET_ERROR_S),
                    }
                    survey_override.update({k: v for k, v in sv.items() if k != "perturb"})
                r = run_variant(case, cfg, mode, survey_override, odo_cache, work)
                r.update({"survey": case.name, "spacing": case.spacing, "sweeps": len(case.truth.times), "seed": case.truth.config.seed, "variant": name})
                log(_fmt(r))
                rows.append(r)
        finally:
            for c in odo_cache.get("_caches", []):
                c.close()
    return rows


def _fmt(r: dict) -> str:
    return (
        f"  {r['survey']:<10} {r['variant']:<52} ATE {r['ate_rmse_m'] * 100:5.2f} cm (max {r['ate_max_m'] * 100:5.1f})  "
        f"map p95 {r['map_p95_m'] * 100:5.2f} cm  ground {r['ground_rmse_m'] * 100:5.2f} cm  {r['time_s']:6.1f} s"
    )
