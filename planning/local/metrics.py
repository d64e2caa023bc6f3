"""Totals and quality metrics of a simulated excavation (excavate_report.json, asdug.tif).

Everything is measured against the site's own layers: the original surface, the
target, the mask codes, and the final simulated surface.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planning.local.mask import BOUNDARY, NODUMP, NOGO, SiteInputs
from planning.local.plan_inputs import PoseInputs
from planning.local.simulate import ExcavationResult

SOIL_TOLERANCE = 1e-3  # m: a cell carries soil when it stands this much above its original height


def asdug_layers(site: SiteInputs, elevation: np.ndarray) -> dict[str, np.ndarray]:
    """Bands of asdug.tif: elevation, cut (original - final, >= 0), fill (final - original, >= 0),
    residual (final - target on dig cells, NaN elsewhere)."""
    with np.errstate(invalid="ignore"):
        diff = elevation - site.elevation0
        residual = np.where(site.dig, elevation - site.target, np.nan)
    return {
        "elevation": elevation.astype(np.float64),
        "cut": np.where(np.isfinite(diff), np.maximum(-diff, 0.0), np.nan),
        "fill": np.where(np.isfinite(diff), np.maximum(diff, 0.0), np.nan),
        "residual": residual,
    }


def report(site: SiteInputs, inputs: PoseInputs, result: ExcavationResult, dig_tolerance: float) -> dict[str, Any]:
    a = site.grid.resolution**2
    h = result.state.elevation
    lay = asdug_layers(site, h)
    dig = site.dig
    res = lay["residual"][dig]
    res = res[np.isfinite(res)]
    cut = float(np.nansum(lay["cut"]) * a)
    fill = float(np.nansum(lay["fill"]) * a)
    with np.errstate(invalid="ignore"):
        todo0 = np.where(dig, np.maximum(site.elevation0 - site.target, 0.0), 0.0)
    design_cut = float(np.nansum(todo0) * a)
    fillc = lay["fill"] > SOIL_TOLERANCE
    forbidden = {
        "no_go": int((fillc & (site.mask == NOGO)).sum()),
        "boundary": int((fillc & (site.mask == BOUNDARY)).sum()),
        "no_dump": int((fillc & (site.mask == NODUMP)).sum()),
        "dig": int((fillc & dig).sum()),
        "no_data": 0,
    }
    recs = result.records
    scoops = [x["volume_m3"] for r in recs for x in r.actions if x["type"] == "scoop"]
    refine = [x["volume_m3"] for r in recs for x in r.actions if x["type"] == "refinement"]
    cycles = sum(r.cycles for r in recs)
    work_time = sum(r.time_s for r in recs)
    cycle_time = sum(x["duration_s"] for r in recs for x in r.actions)
    reasons: dict[str, int] = {}
    for r in recs:
        reasons[r.reason] = reasons.get(r.reason, 0) + 1
    dumped_on: dict[str, float] = {}
    for r in recs:
        for k, v in r.dumped_on_m3.items():
            dumped_on[k] = dumped_on.get(k, 0.0) + v
    unreached = dig & (inputs.owner < 0) & (todo0 > dig_tolerance)
    neutral_left = float(np.nansum(np.where(site.mask == 3, lay["fill"], 0.0)) * a)
    return {
        "poses": len(recs),
        "poses_in_plan": int(len(inputs.poses)),
        "pose_reasons": reasons,
        "dig_cells": int(dig.sum()),
        "design_cut_m3": design_cut,
        "volume_cut_m3": cut,
        "volume_filled_m3": fill,
        "cut_fill_relative_difference": abs(cut - fill) / cut if cut > 0 else 0.0,
        "residual_above_tolerance_fraction": float(np.mean(res > dig_tolerance)) if res.size else 0.0,
        "residual_tolerance_m": dig_tolerance,
        "grade_rmse_m": float(np.sqrt(np.mean(res**2))) if res.size else 0.0,
        "residual_max_m": float(res.max()) if res.size else 0.0,
        "cut_remaining_m3": float(np.sum(np.maximum(res, 0.0)) * a),
        "soil_on_forbidden_cells": forbidden,
        "poses_on_pile": [r.index for r in recs if r.stood_on_pile],
        "poses_on_dug_ground": [r.index for r in recs if r.stood_on_dug],
        "scoops": len(scoops),
        "scoop_volume_mean_m3": float(np.mean(scoops)) if scoops else 0.0,
        "scoop_volume_std_m3": float(np.std(scoops)) if scoops else 0.0,
        "refinement_sweeps": len(refine),
        "cycles": cycles,
        "cycle_time_mean_s": cycle_time / cycles if cycles else 0.0,  # dig + swing + dump + approach
        "estimated_time_s": work_time,
        "dumped_on_m3": dumped_on,
        "rehandled_m3": float(sum(r.rehandled_m3 for r in recs)),
        "carried_m3_per_pose": [round(r.carried_m3, 3) for r in recs],
        "temporary_soil_left_m3": float(np.nansum(np.where(dig, lay["fill"], 0.0)) * a),
        "neutral_soil_left_m3": neutral_left,
        "left_unreached_m3": float(np.sum(np.where(unreached, todo0, 0.0)) * a),
        "seed": result.seed,
        "compute_time_s": result.compute_s,
        "compute_cpu_s": result.cpu_s,
    }
