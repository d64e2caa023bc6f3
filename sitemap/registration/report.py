"""``register_report.json``: what the registration used, rejected and measured."""

from __future__ import annotations

from typing import Any

import numpy as np

from sitemap.io.survey import Survey
from sitemap.registration.config import RegisterConfig
from sitemap.registration.georeference import Georeferenced
from sitemap.registration.gps import fix_residuals, outages
from sitemap.registration.odometry_pass import OdometryRun


def stats(res: np.ndarray) -> dict[str, Any]:
    if len(res) == 0:
        return {"n": 0}
    return {
        "n": int(len(res)),
        "rmse_enu": np.sqrt(np.mean(res**2, axis=0)).round(4).tolist(),
        "max_abs_enu": np.abs(res).max(axis=0).round(4).tolist(),
        "rmse_3d": round(float(np.sqrt(np.mean(np.sum(res**2, axis=1)))), 4),
    }


def report(
    survey: Survey, cfg: RegisterConfig, geo: Georeferenced, run: OdometryRun, n_voxels: int, n_points: int, timings: dict[str, float]
) -> dict[str, Any]:
    frame, meas, active, graph, attempts, breaks, rounds = geo.frame, geo.meas, geo.active, geo.graph, geo.attempts, geo.breaks, geo.rounds
    enu_poses = geo.poses
    span = (float(run.times[0]), float(run.times[-1]))  # reference times (GPS is matched to these)
    res = fix_residuals(graph.shifted(meas), run.times, enu_poses, graph.lever_arm_now())
    inside = np.isfinite(res).all(axis=1)
    used = inside & active
    rejected = np.flatnonzero(inside & ~active)
    gps = survey.gps
    return {
        "survey": str(survey.source),
        "sweeps": {
            "total": len(survey),
            "read": len(survey) - len(survey.skipped),
            "used": len(run.times),
            "dropped": len(survey.skipped) + len(run.dropped),
            "dropped_detail": [{"source": s, "reason": r} for s, r in survey.skipped] + run.dropped,
            "time_span": (float(run.sweep_times[0]), float(run.sweep_times[-1])),
        },
        "odometry_reseeded_from_gps": run.reseeded,
        "odometry_gps_guided": run.gps_guided,
        "odometry_interpolated": run.interpolated,
        "keyframe_steps_refined": sum(T is not None for T in run.refined),
        "keyframes": int(len(run.keyframes)),
        "keyframes_with_gps": len(graph.gps),
        "path_length_m": round(run.path_m, 3),
        "local_frame": {"lat": frame.lat, "lon": frame.lon, "h": frame.h},
        "gps": {
            "fixes": len(gps),
            "usable": len(meas),
            "in_sweep_span": int(inside.sum()),
            "used": int(used.sum()),
            "used_by_quality": {name: int(np.sum(meas.fix[used] == q)) for name, q in (("fixed", 4), ("float", 2), ("single", 1))},
            "rejected_outliers": {
                "count": int(len(rejected)),
                "rows": meas.rows[rejected].tolist(),
                "times": [round(float(t), 6) for t in meas.time[rejected]],
                "residual_m": np.linalg.norm(res[rejected], axis=1).round(3).tolist(),
            },
            "outages_bridged": [
                {"start": round(a, 3), "end": round(b, 3), "duration_s": round(b - a, 3)} for a, b in outages(meas.time[used], *span, cfg.gps.outage_min_s)
            ],
            "residuals_used": stats(res[used]),
            "rejection_rounds": rounds,
        },
        "calibration": geo.calibration,
        "odometry_breaks": [
            {
                "time_from": round(float(run.times[run.keyframes[k]]), 3),
                "time_to": round(float(run.times[run.keyframes[k + 1]]), 3),
                "gps_mismatch_m": round(m, 3),
            }
            for k, m in breaks
        ],
        "loops": {
            "submaps": len(run.submaps),
            "candidates_tried": len(attempts),
            "accepted": len(graph.loops),
            "closures": [
                {"i": lc.i, "j": lc.j, "time_i": round(lc.time_i, 3), "time_j": round(lc.time_j, 3), "fitness": round(lc.fitness, 4), "rmse": round(lc.rmse, 4)}
                for lc in graph.loops
            ],
            "rejected": [
                {
                    "i": a.i,
                    "j": a.j,
                    "fitness": round(a.fitness, 4),
                    "rmse": round(a.rmse, 4),
                    "correction_m": round(a.correction_m, 3),
                    "correction_deg": round(a.correction_deg, 3),
                }
                for a in attempts
                if not a.accepted
            ],
        },
        "map": {"voxel_m": cfg.mapping.voxel_m, "voxels": n_voxels, "points": n_points, "removed_as_outliers": n_voxels - n_points},
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
        "config": {"register": cfg.model_dump(mode="json"), "survey": survey.config.model_dump(mode="json")},
    }
