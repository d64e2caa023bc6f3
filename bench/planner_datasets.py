"""The planner benchmark's datasets and fixed tables: where the sites come from, the
paper's values, the runs per dataset (used by ``bench.bench_planner``)."""

from __future__ import annotations

from pathlib import Path

from planning.bench.datasets import CROP_DATASETS

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "data" / "benchmarks"
RESULTS = REPO / "bench" / "results" / "planner.json"
SECTION = REPO / "bench" / "planner.md"

# Paper (Terenzi & Hutter, IEEE T-FR 2024) Table 3 coverage and Table 2 Foundations scores;
# the remaining table entries were not available to us (None).
PAPER = {
    "foundations": {"coverage": 0.982, "S_w": 19.89, "S_p": 5.08},
    "exterior": {"coverage": 0.972, "S_w": None, "S_p": None},
    "exterior-traversable": {"coverage": 0.978, "S_w": None, "S_p": None},
    "crops": {"coverage": 0.991, "S_w": None, "S_p": None},
    "exterior-crops": {"coverage": 0.982, "S_w": None, "S_p": None},
}
TITLES = {
    "foundations": "Foundations",
    "exterior": "Exterior Foundations",
    "exterior-traversable": "Exterior Foundations Traversable",
    "crops": "Crops",
    "exterior-crops": "Exterior Crops",
}
DEFAULT_CROP_LIMIT = 2  # crop windows of the default (subset) run
# Runs per dataset: (label, planner, orientation optimisation)
RUNS = [("full", "full", True), ("full, θ = φ", "full", False), ("zig-zag", "zigzag", False)]


def _sites(dataset: str, limit: int | None, crop_limit: int | None, full: bool):
    from planning.bench.datasets import build_sites, read_footprints

    if dataset in CROP_DATASETS:
        fp, win = _windows_by_size(slice(None, crop_limit))
        return build_sites(dataset, fp, win), (fp, win)
    fp = read_footprints(DATA / "zurich_foundations_dev.geojson")
    return build_sites(dataset, fp, limit=None if full else limit), (fp,)


def _windows_by_size(part: slice):
    """(buildings, the crop windows sorted smallest first and sliced by ``part``).
    Smallest first: a 1 km crop holds a thousand buildings (minutes to hours a site),
    so an interrupted full run has done the small ones."""
    from planning.bench.datasets import read_footprints

    fp = read_footprints(DATA / "zurich_buildings_all.geojson")
    win = read_footprints(DATA / "zurich_crops_dev.geojson")
    order = sorted(range(len(win.polygons)), key=lambda i: win.polygons[i].area)[part]
    win.ids = [win.ids[i] for i in order]
    win.polygons = [win.polygons[i] for i in order]
    return fp, win


def _skipped_dig_areas(dataset: str, crop_limit: int) -> list[float]:
    """Dig areas of the crop windows a ``--crop-limit`` run leaves out (for the time estimate)."""
    from planning.bench.datasets import build_sites

    fp, win = _windows_by_size(slice(crop_limit, None))
    return [s.dig_area_m2 for s in build_sites(dataset, fp, win)] if win.ids else []


def _n_windows() -> int:
    from planning.bench.datasets import read_footprints

    return len(read_footprints(DATA / "zurich_crops_dev.geojson").ids)
