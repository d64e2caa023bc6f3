"""The planner benchmark's markdown section (``bench/planner.md``) from the recorded results."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bench.planner_datasets import PAPER, RESULTS, SECTION, TITLES
from bench.planner_scores import CEILING_BELOW, paired_ratios, time_scaling
from planning.bench.datasets import CROP_DATASETS


def _scaling_lines(runs: list[dict[str, Any]]) -> list[str]:
    out = []
    for r in runs:
        if r["dataset"] not in CROP_DATASETS or r["planner"] != "full":
            continue
        fit = time_scaling(r["per_site"])
        if fit is None:
            continue
        b, c = fit
        line = f"{TITLES[r['dataset']]} {_label(r)}: planning time ∝ A_d^{b:.2f} over its {r['sites']} windows (log-log fit)"
        skipped = r.get("skipped_dig_area_m2") or []
        if skipped:
            hours = sum(c * a**b for a in skipped) / 3600
            line += (
                f"; the {len(skipped)} larger windows not run ({sum(skipped) / 1e6:.1f} M m² dug, up to "
                f"{max(skipped) / 1e3:.0f} k m²) would take about {hours:.0f} CPU-hours by that fit"
            )
        out.append(line + ".")
    return out


def _ceiling_lines(runs: list[dict[str, Any]]) -> list[str]:
    out = []
    for r in runs:
        ceil = r.get("coverage_ceiling")
        if not ceil:
            continue
        rows = {x["id"]: x for x in r["per_site"]}
        got = [rows[k]["coverage"] for k in ceil if k in rows and rows[k].get("coverage") is not None]
        top = [ceil[k] for k in ceil if k in rows and rows[k].get("coverage") is not None]
        if not got:
            continue
        out.append(
            f"{TITLES[r['dataset']]} {_label(r)}: {len(got)} site(s) below {CEILING_BELOW:g} coverage; there the coverage is "
            f"{sum(got) / len(got):.3f} (mean) of a ceiling of {sum(top) / len(top):.3f} - the dig cells within R_max of any "
            "stand clear of obstacles and on the map (safety margin included); the rest no planner reaches "
            "(passages narrower than the machine)."
        )
    return out


def _ratio_lines(summaries: list[dict[str, Any]], brief: bool = False) -> list[str]:
    ratios = paired_ratios(summaries)
    if not ratios:
        return []
    lines = [
        "Full planner ÷ zig-zag, paired (as above):"
        if brief
        else "Full planner ÷ zig-zag, paired: means over the sites both planned, success or not (below 1 is better for "
        "S_p, S_w and time, above 1 for coverage; time: ratio of the medians):",
        "",
        "| dataset | paired sites | S_p | S_w | coverage | strict coverage | median time |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for ds, r in ratios.items():
        lines.append(
            f"| {TITLES[ds]} | {r['paired_sites']} | {_num(r['S_p'])} | {_num(r['S_w'])} | {_num(r['coverage'], 3)} | "
            f"{_num(r['coverage_strict'], 3)} | {_num(r['plan_time_s'], 1)} |"
        )
    return lines


def _m(d: dict[str, Any] | None) -> float | None:
    return None if d is None else d.get("mean")


def _fmt(d: dict[str, Any], digits: int = 2) -> str:
    if d.get("mean") is None:
        return "–"
    return f"{d['mean']:.{digits}f} ({d['std']:.{digits}f})"


def _num(v: float | None, digits: int = 2) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _label(s: dict[str, Any]) -> str:
    if s["planner"] != "full":
        return "zig-zag"
    return "full" if s["orientation_optimization"] else "full, θ = φ"


def goals(summaries: list[dict[str, Any]]) -> list[tuple[str, bool | None, str]]:
    """The issue's goals, checked against the full planner (with orientation optimisation)."""
    full = {s["dataset"]: s for s in summaries if s["planner"] == "full" and s["orientation_optimization"]}
    out: list[tuple[str, bool | None, str]] = []
    for ds, s in full.items():
        out.append((f"{TITLES[ds]}: 100 % success", s["success_rate"] == 1.0, f"{100 * (s['success_rate'] or 0):.1f} %"))
        cov = _m(s["coverage"])
        out.append((f"{TITLES[ds]}: coverage ≥ 0.99", None if cov is None else cov >= 0.99, _num(cov, 3)))
    f = full.get("foundations")
    if f is not None:
        strict, sw, sp, t = _m(f["coverage_strict"]), _m(f["S_w_digbench"]), _m(f["S_p"]), f["plan_time_s"]["median"]
        out.append(("Foundations: strict coverage ≥ 0.99", None if strict is None else strict >= 0.99, _num(strict, 3)))
        out.append(("Foundations: S_w (digbench form) ≤ 16", None if sw is None else sw <= 16, _num(sw)))
        out.append(("Foundations: S_p ≤ 4.0", None if sp is None else sp <= 4.0, _num(sp)))
        out.append(("Foundations: median planning time ≤ 2 s", None if t is None else t <= 2.0, _num(t)))
    return out


def _run_line(meta: dict[str, Any]) -> str:
    datasets = meta.get("datasets") or list(PAPER)
    runs = meta.get("runs") or []
    no_phi = bool(runs) and not any(r["planner"] == "full" and not r["orientation_optimization"] for r in runs)
    cmd = (
        "python -m bench.bench_planner"
        + (" --full" if meta["full"] else "")
        + (" --no-fixed-axis" if no_phi else "")
        + (f" --crop-limit {meta['crop_limit']}" if meta["full"] and meta.get("crop_limit") else "")
        + ("" if list(datasets) == list(PAPER) else f" --datasets {','.join(datasets)}")
    )
    resumed = [f"{TITLES[r['dataset']]} {_label(r)} {r['resumed_sites']}" for r in runs if r.get("resumed_sites")]
    if resumed:
        scope_note = " Resumed from the journal of an interrupted run (sites done before; the wall times cover the rest): " + ", ".join(resumed) + "."
    else:
        scope_note = ""
    if meta["full"] and meta.get("crop_limit"):
        scope = f"Every building site; the {meta['crop_limit']} smallest of the {meta.get('crop_windows_total', '?')} crop windows."
    else:
        scope = (
            "Every site."
            if meta["full"]
            else f"Subset: the first {meta['limit']} buildings of each building dataset, the {meta['crop_limit']} smallest crop windows (`--full` for all)."
        )
    workers = f"{meta['workers']} single-threaded dask worker{'s' if meta['workers'] != 1 else ''}"
    return f"`{cmd}` — {meta['when']}, {meta['machine_info']}, {workers}, {meta['wall_s']:.0f} s wall. {scope}{scope_note}"


def _table_lines(summaries: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| dataset | planner | sites | success | S_p | S_w | S_w (digbench) | coverage | strict coverage "
        "| time median / max [s] | paper S_p | paper S_w | paper coverage |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in summaries:
        p = PAPER[s["dataset"]]
        label = _label(s)
        first = s["planner"] == "full" and s["orientation_optimization"]
        t = s["plan_time_s"]
        succ = "–" if s["success_rate"] is None else f"{100 * s['success_rate']:.1f} %"
        lines.append(
            f"| {TITLES[s['dataset']] if first else ''} | {label} | {s['sites']} | {succ} | "
            f"{_fmt(s['S_p'])} | {_fmt(s['S_w'])} | {_fmt(s['S_w_digbench'])} | {_fmt(s['coverage'], 3)} | {_fmt(s['coverage_strict'], 3)} | "
            f"{_num(t['median'])} / {_num(t['max'])} | " + (f"{_num(p['S_p'])} | {_num(p['S_w'])} | {_num(p['coverage'], 3)} |" if first else " | | |")
        )
    return lines


def _walls(summaries: list[dict[str, Any]]) -> str:
    """Wall time of each run over all its sites (the 'whole set on 2 cores' goal)."""
    parts = []
    for s in summaries:
        if s.get("wall_s") is None:
            continue
        part = f"{TITLES[s['dataset']]} {_label(s)} {s['wall_s']:.0f} s"
        total = (s.get("plan_time_s") or {}).get("total")
        if s.get("resumed_sites") and total:
            part += f" (resumed; its sites' planning times sum to {total / 3600:.1f} CPU-h)"
        parts.append(part)
    return "Wall time per run (all its sites, all workers): " + "; ".join(parts) + "." if parts else ""


def _largest_records(docs: list[dict[str, Any]]) -> list[tuple[dict[str, Any], list[dict[str, Any]]]]:
    """Per dataset (paper order), the recorded document whose full-planner run has the
    most sites, with that document's runs of the dataset."""
    out = []
    for ds in PAPER:
        best = None
        for doc in docs:
            full = [r for r in doc["runs"] if r["dataset"] == ds and r["planner"] == "full" and r["orientation_optimization"]]
            if full and (best is None or full[0]["sites"] > best[0]):
                best = (full[0]["sites"], doc)
        if best is not None:
            out.append((best[1], [r for r in best[1]["runs"] if r["dataset"] == ds]))
    return out


def _headline_lines(docs: list[dict[str, Any]]) -> list[str]:
    """The largest record of each dataset in one table, and the goals checked on it."""
    recs = _largest_records(docs)
    if not recs:
        return []
    lines = [
        "Largest record of each dataset, full planner with orientation optimisation (mean over successful sites; the records themselves follow below):",
        "",
        "| dataset | sites | success | coverage | strict coverage | S_p | S_w (digbench) | time median / max [s] | zig-zag success | paper coverage | record |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    runs: list[dict[str, Any]] = []
    for doc, rs in recs:
        runs += rs
        f = next(r for r in rs if r["planner"] == "full" and r["orientation_optimization"])
        z = next((r for r in rs if r["planner"] == "zigzag"), None)
        t = f["plan_time_s"]
        zs = "–" if z is None or z["success_rate"] is None else f"{100 * z['success_rate']:.1f} %"
        n = f"{f['sites']}" if doc.get("full") and not doc.get("crop_limit") else f"{f['sites']} (subset)"
        lines.append(
            f"| {TITLES[f['dataset']]} | {n} | {100 * (f['success_rate'] or 0):.1f} % | {_num(_m(f['coverage']), 3)} | "
            f"{_num(_m(f['coverage_strict']), 3)} | {_num(_m(f['S_p']))} | {_num(_m(f['S_w_digbench']))} | {_num(t['median'])} / {_num(t['max'])} | "
            f"{zs} | {_num(PAPER[f['dataset']]['coverage'], 3)} | `{doc.get('file', '')}` |"
        )
    lines += ["", "Goals (issue 5) on these records:", ""]
    for name, ok, val in goals(runs):
        mark = "n/a" if ok is None else ("✓" if ok else "✗")
        lines.append(f"- {mark} {name} — {val}")
    return lines


def markdown(summaries: list[dict[str, Any]], meta: dict[str, Any], others: list[dict[str, Any]] | None = None) -> str:
    """The BENCHMARKS.md section: the five-dataset table beside the paper's values.

    ``others``: earlier recorded runs (results JSON documents) shown after this one.
    """
    lines = [
        "## Global planner: the paper's five datasets (Tables 2 and 3)",
        "",
        *_headline_lines([{**meta, "runs": summaries}, *(others or [])]),
        "",
        "### Default run (`make bench`)",
        "",
        _run_line(meta),
        "",
        "Success: the planner returned base poses and every pose's footprint is collision-free, on the map and never on "
        "dug ground. S_p = L_p/√A_d (eq. 10); S_w = N_w·A_w/A_d with A_w = ½πR_max² (eq. 11) and, in the digbench form "
        "the paper's tables compare with, A_w = π²/2·R_max²; coverage = dig cells within R_max of a base pose (the paper's); "
        "strict = dig cells inside some pose's front or front-side dig zone. Mean (std) over successful sites; planning "
        "time (one core) median / max over all sites. Definitions and dataset construction: docs/plan_files.md.",
        "",
        *_table_lines(summaries),
        "",
        _walls(summaries),
    ]
    notes = _ceiling_lines(summaries) + _scaling_lines(summaries)
    if notes:
        lines += ["", *[f"- {n}" for n in notes]]
    lines += ["", *_ratio_lines(summaries)]
    lines += ["", "Goals (issue 5), full planner with orientation optimisation:", ""]
    for name, ok, val in goals(summaries):
        mark = "n/a" if ok is None else ("✓" if ok else "✗")
        lines.append(f"- {mark} {name} — {val}")
    fails = [(s["dataset"], _label(s), r) for s in summaries for r in s["per_site"] if not r.get("success")]
    if fails:
        lines += ["", "Failures (first five per run):", ""]
        seen: dict[tuple[str, str], int] = {}
        for ds, pl, r in fails:
            k = (ds, pl)
            seen[k] = seen.get(k, 0) + 1
            if seen[k] <= 5:
                lines.append(f"- {TITLES[ds]}, {pl}, site `{r['id']}`: {(r.get('error') or '').splitlines()[0][:240]}")
    for doc in others or []:
        lines += ["", f"### Also recorded: `{doc['file']}`", "", _run_line(doc), "", *_table_lines(doc["runs"]), "", _walls(doc["runs"])]
        notes = _ceiling_lines(doc["runs"]) + _scaling_lines(doc["runs"])
        if notes:
            lines += ["", *[f"- {n}" for n in notes]]
        lines += ["", *_ratio_lines(doc["runs"], brief=True)]
        missed = [f"- ✗ {name} — {val}" for name, ok, val in goals(doc["runs"]) if ok is False]
        if missed:
            lines += ["", "Goals missed there:", "", *missed]
    lines += [
        "",
        "Paper values: Table 3 coverage for all five datasets and Table 2 S_w, S_p for Foundations; the other Table 2 "
        "entries were not available to us. The zig-zag baseline lays lanes along each area's main axis, ignores "
        "obstacles for the layout and drops (counts) poses that collide or leave the map.",
        "",
        f"Data: {meta['attribution']}.",
        "",
    ]
    return "\n".join(lines)


def render(md: Path = SECTION, primary: Path | None = None) -> None:
    """Write the BENCHMARKS section from every recorded ``planner*.json`` beside
    ``primary`` (default ``bench/results/``): the default five-dataset run
    (``planner.json``) first, else ``primary``, the others below it."""
    from sitemap.io.atomic import write_text_atomic

    folder = Path(primary).parent if primary is not None else RESULTS.parent
    default = folder / RESULTS.name
    docs = []
    for f in sorted(folder.glob("planner*.json")):
        try:
            doc = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        if doc.get("benchmark") == "planner" and doc.get("runs"):
            doc["file"] = f"bench/results/{f.name}"
            docs.append((f, doc))
    if not docs:
        return
    first = default if default.exists() else (primary or docs[0][0])
    main_doc = next((d for f, d in docs if f.resolve() == Path(first).resolve()), docs[0][1])
    others = [d for _, d in docs if d is not main_doc]
    write_text_atomic(md, markdown(main_doc["runs"], main_doc, others) + _identity_text(folder / "plan_identity.json"))


def _identity_text(path: Path) -> str:
    """The recorded same-plans check (``python -m bench.compare_plans compare --record``), or nothing."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return ""
    lines = [
        "",
        "### Same plans before and after a restructure (`bench/results/plan_identity.json`)",
        "",
        f"{doc['note']} Recorded {doc['when']}: {doc['compared']} plans compared, {doc['same']} the same (poses to 1 mm, "
        f"ids and benchmark scores equal; {doc['bit_identical']} with bit-identical poses), {doc['differ']} differ.",
    ]
    lines += [f"- {' / '.join(map(str, d['plan']))}: {'; '.join(d['what'])}" for d in doc["differences"][:20]]
    return "\n".join(lines) + "\n"
