"""Provenance of a site directory's stages: which record each stage keeps, whether its
outputs are current for given inputs, and the clean-up after a failed stage.

``sitemap run`` re-runs a stage when its record (sitemap.provenance) does not match
the inputs' content, the --config file, the effective settings or the sitemap
version. A failed stage removes its own and every later stage's outputs whose
record no longer matches the inputs present, so a site directory never holds a
plan made for another design or terrain.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.stages import PIPELINE
from sitemap import provenance

ORDER = tuple(s.name for s in PIPELINE)


@dataclass(frozen=True)
class StageFiles:
    """One stage's outputs in a site directory and where its record lives."""

    name: str
    outputs: tuple[Path, ...]
    record_file: Path
    inputs: dict[str, Path | None]  # the inputs inside the site directory (external ones are added by the caller)


def stage_files(sd: Any, name: str, survey: Path | None = None, design: Path | None = None) -> StageFiles:
    """The files of stage ``name`` (pipelines.stages) in the site directory ``sd``."""
    stage = next((s for s in PIPELINE if s.name == name), None)
    if stage is None:
        raise ValueError(f"unknown stage {name!r}")
    given = {"survey": survey, "design": design}
    inputs = {key: given[attr] if attr in given else sd.file(attr) for key, attr in stage.record_inputs}
    return StageFiles(name, tuple(sd.file(k) for k in stage.outputs), sd.file(stage.record), inputs)


def default_settings(name: str, config: Path | None) -> dict[str, Any]:
    """The effective settings of a stage run without CLI options (what ``sitemap run`` does);
    each stage command hashes the same keys with its options applied."""
    from sitemap.config import load_model
    from sitemap.machine import MachineProfile

    if name == "register":
        from sitemap.registration.config import RegisterConfig

        return {"register": load_model(RegisterConfig, config, section="register"), "options": register_options()}
    if name == "rasterize":
        from sitemap.raster.config import RasterConfig

        return {"rasterize": load_model(RasterConfig, config, section="rasterize"), "machine": MachineProfile.load(None), "options": rasterize_options()}
    if name == "layers":
        from sitemap.layers.config import LayersConfig

        return {"layers": load_model(LayersConfig, config, section="layers")}
    if name == "plan":
        from planning.config import PlannerConfig

        return {
            "plan": load_model(PlannerConfig, config, section="plan"),
            "machine": load_model(MachineProfile, config, section="machine"),
            "options": plan_options(),
        }
    if name == "excavate":
        from planning.local import LocalPlannerConfig

        return {"excavate": load_model(LocalPlannerConfig, config, section="excavate"), "options": excavate_options()}
    raise ValueError(f"unknown stage {name!r}")


# Options that change a stage's output but live in no config model; None/False = unset.
def register_options(lever_arm: Any = None, time_offset: Any = None, cloud_topic: Any = None, gps_topic: Any = None) -> dict[str, Any]:
    return {"lever_arm": lever_arm, "time_offset_s": time_offset, "cloud_topic": cloud_topic, "gps_topic": gps_topic}


def rasterize_options(bounds: Any = None, cog: bool = False) -> dict[str, Any]:
    return {"bounds": bounds, "cog": bool(cog)}


def plan_options(no_zones: bool = False, no_paths: bool = False) -> dict[str, Any]:
    return {"no_zones": bool(no_zones), "no_paths": bool(no_paths)}


def excavate_options(machine: Any = None, until_pose: Any = None, seed: int = 0) -> dict[str, Any]:
    return {"machine": str(machine) if machine is not None else None, "until_pose": until_pose, "seed": int(seed)}


def read_record(sf: StageFiles) -> dict[str, Any] | None:
    return provenance.from_json_file(sf.record_file)


def stale_reasons(sd: Any, name: str, survey: Path | None, design: Path | None, config: Path | None) -> list[str]:
    """Why stage ``name`` must run again in ``sd`` for these inputs; [] when its outputs are current."""
    sf = stage_files(sd, name, survey, design)
    missing = [p.name for p in sf.outputs if not p.exists()]
    if missing:
        return [f"{', '.join(missing)} missing"]
    return provenance.changes(read_record(sf), sf.inputs, config, provenance.config_sha256(default_settings(name, config)))


def prune_after_failure(site: Path | str, failed: str, survey: Path | None = None, design: Path | None = None) -> list[Path]:
    """After stage ``failed`` did not finish: remove the outputs of it and of every later
    stage whose record does not match the inputs now present (or that have no record).

    Settings are not compared here: a plan made for the same site.tif with other
    options is still a plan for this design; only inputs are.
    """
    from pipelines.site import SiteDir

    root = Path(site)
    if not root.is_dir():
        return []
    sd = SiteDir(root)
    removed: list[Path] = []
    for name in ORDER[ORDER.index(failed) :]:
        sf = stage_files(sd, name, survey if name == "register" else None, design if name == "layers" else None)
        present = [p for p in sf.outputs if p.exists()]
        if not present:
            continue
        rec = read_record(sf)
        # An external input not given (e.g. the design of a layers run that failed
        # before reading it) is not compared; the site's own files always are.
        inputs = {k: v for k, v in sf.inputs.items() if v is not None}
        if provenance.changes(rec, inputs, check_config=False, partial=True):
            removed += provenance.remove_outputs(sf.outputs)
    return removed
