"""The one stage registry (pipelines/stages.py) drives the CLI, the site directory and `run`."""

from __future__ import annotations

from pathlib import Path

from pipelines.cli import app
from pipelines.run import _stages
from pipelines.site import SiteDir
from pipelines.stages import PIPELINE, SITE_FILES, STAGES


def test_cli_has_a_command_a_stage_in_order():
    names = [c.name for c in app.registered_commands]
    assert names == [s.name for s in STAGES]


def test_site_files_are_the_contract_names():
    sd = SiteDir(Path("S"))
    # the site-directory contract (README's file table)
    expected = {
        "map_laz": "map.laz",
        "trajectory_csv": "trajectory.csv",
        "register_report": "register_report.json",
        "terrain_tif": "terrain.tif",
        "terrain_png": "terrain.png",
        "rasterize_report": "rasterize_report.json",
        "site_tif": "site.tif",
        "site_png": "site.png",
        "site_layers_kml": "site_layers.kml",
        "layers_report": "layers_report.json",
        "plan_dir": "plan",
        "plan_json": "plan/plan.json",
        "plan_geojson": "plan/plan.geojson",
        "plan_kml": "plan/plan.kml",
        "plan_png": "plan/plan.png",
        "plan_paths": "plan/paths.json",
        "asdug_tif": "asdug.tif",
        "excavation_json": "plan/excavation.json",
        "excavation_png": "plan/excavation.png",
        "excavation_gif": "plan/excavation.gif",
        "excavate_report": "excavate_report.json",
        "site_mask_tif": "site_mask.tif",
    }
    assert set(expected) <= set(SITE_FILES)  # stages may add files; these are the contract's
    for attr, rel in expected.items():
        assert getattr(sd, attr) == Path("S") / rel


def test_run_steps_chain_outputs_to_inputs():
    steps = _stages(Path("survey"), Path("design.kml"), SiteDir(Path("S")), None)
    assert [s[0] for s in steps] == [s.name for s in PIPELINE] == ["register", "rasterize", "layers", "plan", "excavate"]
    assert steps[0][1] == ["register", "survey"] and steps[1][1] == ["rasterize", "S/map.laz"]
    assert steps[2][1] == ["layers", "design.kml"] and steps[3][1] == ["plan"] and steps[4][1] == ["excavate"]
    # every stage after the first reads what an earlier one wrote
    for k in range(1, len(steps)):
        earlier = {p for s in steps[:k] for p in s[3]}
        assert any(p in earlier for p in steps[k][2]), steps[k][0]
