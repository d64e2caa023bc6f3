"""plan/excavation.json: the simulated run, following ``planning/schema/excavation.schema.json``.

Validated on write (:func:`to_json`) and on read (:func:`from_json`, one-line
:class:`SitemapError` for a missing file, bad JSON, a schema violation or a newer
major version).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from functools import lru_cache
from pathlib import Path
from typing import Any

from planning.local.simulate import ExcavationResult
from sitemap.io.jsondoc import check_versioned, read_json_object

EXCAVATION_SCHEMA_VERSION = "1.1.0"  # 1.1.0: carried_m3 per pose, dump surface "temporary"
SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schema" / "excavation.schema.json"


@lru_cache(maxsize=1)
def excavation_schema() -> dict[str, Any]:
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


def _r(v: float, n: int = 4) -> float:
    return round(float(v), n)


def to_dict(result: ExcavationResult, *, crs, transform, shape, plan_name: str, config: dict[str, Any], totals: dict[str, Any]) -> dict[str, Any]:
    from sitemap import __version__ as version

    poses = []
    for rec in result.records:
        zones = [dict(z, ended=rec.zone_endings[z["name"]]) if z["name"] in rec.zone_endings else dict(z) for z in rec.zones]
        actions = []
        for a in rec.actions:
            b = {k: ([_r(c, 3) for c in v] if isinstance(v, list) else _r(v) if isinstance(v, float) else v) for k, v in a.items()}
            actions.append(b)
        poses.append(
            {
                "index": rec.index,
                "pose": {"x_m": rec.pose[0], "y_m": rec.pose[1], "yaw_rad": rec.pose[2]},
                "zones": zones,
                "actions": actions,
                "volume_dug_m3": _r(rec.dug_m3),
                "volume_rehandled_m3": _r(rec.rehandled_m3),
                "carried_m3": _r(rec.carried_m3),
                "volume_dumped_m3": {k: _r(v) for k, v in rec.dumped_m3.items()},
                "volume_dumped_on_m3": {k: _r(v) for k, v in rec.dumped_on_m3.items()},
                "scoops": rec.scoops,
                "refinements": rec.refinements,
                "cycles": rec.cycles,
                "estimated_time_s": _r(rec.time_s, 1),
                "reason": rec.reason,
                "left_to_next_pose_m3": _r(rec.left_m3),
                "stood_on_pile": rec.stood_on_pile,
                "stood_on_dug_ground": rec.stood_on_dug,
            }
        )
    epsg = crs.to_epsg()
    return {
        "schema_version": EXCAVATION_SCHEMA_VERSION,
        "generator": {"name": "sitemap", "version": version, "created": datetime.now(UTC).isoformat(timespec="seconds")},
        "site": {
            "crs": {"wkt": crs.to_wkt(), "epsg": int(epsg) if epsg is not None else None},
            "grid": {"transform": [float(v) for v in tuple(transform)[:6]], "rows": int(shape[0]), "cols": int(shape[1])},
            "plan": plan_name,
        },
        "seed": int(result.seed),
        "config": config,
        "poses": poses,
        "totals": totals,
    }


def validate(doc: dict[str, Any]) -> None:
    import jsonschema

    jsonschema.Draft202012Validator(excavation_schema()).validate(doc)


def to_json(doc: dict[str, Any]) -> str:
    validate(doc)
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def from_json(path: str | Path) -> dict[str, Any]:
    """excavation.json read back: one JSON object of this major version, following the schema."""
    path = Path(path)
    doc = read_json_object(path, "excavation.json")
    check_versioned(doc, EXCAVATION_SCHEMA_VERSION, "excavation", validate, path)
    return doc
