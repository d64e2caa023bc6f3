"""paths.json: the drivable path of every leg between consecutive base poses (docs/navigation.md).

    {"legs": [{"from": i, "to": j, "solved": bool,
               "states": [{"x_m", "y_m", "yaw_rad", "reverse"}, ...],
               "length_m", "cost", "time_s", "trials", "reason"}, ...],
     "seed": ..., ...}

Pose indices are those of plan.json's ``base_poses``; coordinates are site-CRS
metres, yaw counter-clockwise from the CRS x axis. These names are a contract.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from planning.io.plan_json import _generator, json_safe
from sitemap.errors import SitemapError
from sitemap.io.jsondoc import read_json_object

PATHS_VERSION = "1.0.0"
LEG_KEYS = ("from", "to", "solved", "states", "length_m", "cost", "time_s", "trials", "reason")
STATE_KEYS = ("x_m", "y_m", "yaw_rad", "reverse")


def paths_doc(legs: list[dict[str, Any]], seed: int, config: dict[str, Any], crs_wkt: str | None = None) -> dict[str, Any]:
    solved = [leg for leg in legs if leg["solved"]]
    times = sorted(leg["time_s"] for leg in legs)
    return json_safe(
        {
            "version": PATHS_VERSION,
            "generator": _generator(),
            "seed": int(seed),
            "crs_wkt": crs_wkt,
            "config": config,
            "summary": {
                "legs": len(legs),
                "solved": len(solved),
                "length_m": float(sum(leg["length_m"] for leg in solved)),
                "time_s_median": times[len(times) // 2] if times else None,
            },
            "legs": legs,
        }
    )


def check_paths_doc(doc: Any, path: Path | None = None) -> None:
    """Raise a one-line SitemapError unless ``doc`` has the contract's keys and types."""
    if not isinstance(doc, dict) or not isinstance(doc.get("legs"), list):
        raise SitemapError("paths.json must hold an object with a 'legs' list", path)
    for k, leg in enumerate(doc["legs"]):
        missing = [key for key in LEG_KEYS if key not in leg]
        if missing:
            raise SitemapError(f"leg {k} lacks {', '.join(missing)}", path)
        for s in leg["states"]:
            if any(key not in s for key in STATE_KEYS) or not all(math.isfinite(float(s[key])) for key in STATE_KEYS[:3]):
                raise SitemapError(f"leg {k} ({leg['from']} -> {leg['to']}) has a state without finite {', '.join(STATE_KEYS)}", path)
        if leg["solved"] and len(leg["states"]) < 2:
            raise SitemapError(f"leg {k} ({leg['from']} -> {leg['to']}) is solved but has fewer than 2 states", path)


def paths_text(doc: dict[str, Any]) -> str:
    check_paths_doc(doc)
    return json.dumps(doc, allow_nan=False) + "\n"


def read_paths(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    doc = read_json_object(path, "paths.json")
    check_paths_doc(doc, path)
    return doc


def runs(leg: dict[str, Any]) -> list[tuple[bool, list[tuple[float, float]]]]:
    """A leg's states split into runs of one direction: (reverse, [(x, y), ...]); consecutive
    runs share their cusp state so the drawn line is continuous."""
    out: list[tuple[bool, list[tuple[float, float]]]] = []
    for s in leg.get("states") or []:
        xy = (float(s["x_m"]), float(s["y_m"]))
        rev = bool(s["reverse"])
        if out and out[-1][0] == rev:
            out[-1][1].append(xy)
        else:
            if out:
                out[-1][1].append(xy)
            out.append((rev, [xy]))
    return [(r, pts) for r, pts in out if len(pts) >= 2]
